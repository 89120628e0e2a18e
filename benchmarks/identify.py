"""Latency of identification per 640x480 frame, per stage, with 1, 5 and 20 models.

Usage::

    python benchmarks/identify.py [--detector SURF] [--frames 30] [--models 1,5,20] [--json]
                                  [--texture-poor]

Frames are rendered by the simulated cell (services.sim) at the home pose: both clips
and three distractors at random positions and yaws (seeds 2000...). Models are taught
from rendered teaching scenes: each object of the sim's catalogue alone, square to
the image, boxed on its top face (full face, then its left and right halves), in the
order yellow clip, white clip, blue box, red card, green tag, ... so the 5-model set
holds the five objects in the frames and the 20-model set adds the rest and halves.

Timing: the vision process's thread policy (services.thread_policy, role "vision":
one BLAS thread, one OpenCV thread); an Identifier is built once per
model set (model crops described once, outside the timing), two warm-up frames, then
each frame's wall time around ``Identifier.identify`` and the stage times it reports
(detect = frame keypoints + descriptors, shared by all models; match = k-NN ratio
matching summed over models; homography = RANSAC + outline checks summed over models
and rounds; colour = H-S bin image + back projection over the outlines), and the CPU
time of the identifying thread (``time.thread_time``: on a machine shared with other
jobs the wall times include waiting for a core, the CPU time does not). Prints median
and p95 in ms. A script: it prints figures, asserts nothing.

``--texture-poor`` renders the frames with the sim's plain blocks in them too
(``World.random(..., plain_blocks=True)``: the other objects keep their places) and adds
the row ``<detector>/4+shape``: the first 4 feature models and the plain block's model
(the texture-poor method, services.vision.region), beside ``<detector>/5`` on the same
frames.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os
import time  # noqa: E402

import numpy as np  # noqa: E402

from services import thread_policy  # noqa: E402
from services.sim.render import Renderer, project_point  # noqa: E402
from services.sim.world import World, default_intrinsics, home_camera_pose  # noqa: E402
from services.vision.features import DETECTORS, DetectorSettings  # noqa: E402
from services.vision.identify import Identifier  # noqa: E402
from services.vision.models import TooFewKeypointsError, teach  # noqa: E402

STAGES = ("detect", "match", "homography", "colour", "total", "cpu")
ORDER = ("yellow_clip", "white_clip", "blue_box", "red_card", "green_tag", "orange_puck",
         "purple_block", "cyan_strip")


def teach_models(detector: DetectorSettings, count: int):
    """Up to ``count`` models from teaching scenes of the sim's objects."""
    intr, t_cam = default_intrinsics(), home_camera_pose()
    renderer = Renderer(intr, noise_sigma=2.0, rng=0)
    full = World.random(0, n_distractors=6)
    names = [n for n in ORDER if any(o.name == n for o in full.objects)]
    crops = {"full": [], "left": [], "right": []}
    for name in names:
        world = World.random(0, n_distractors=6)
        for other in [o.name for o in world.objects if o.name != name]:
            world.remove(other)
        world.place(name, 420.0, 0.0, 0.0)
        obj = world.get(name)
        t = world.object_matrix(obj)
        hw, hl = obj.width_mm / 2, obj.length_mm / 2
        pts = [t[:3, :3] @ np.array([x, y, obj.height_mm]) + t[:3, 3]
               for x, y in ((-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl))]
        px = np.array([project_point(intr, t_cam, p) for p in pts])
        x0, y0 = np.ceil(px.min(0) + 3).astype(int)
        x1, y1 = np.floor(px.max(0) - 3).astype(int)
        image = renderer.render(world, t_cam)
        w, h = int(x1 - x0), int(y1 - y0)
        boxes = {"full": (x0, y0, w, h), "left": (x0, y0, w // 2, h),
                 "right": (x0 + w // 2, y0, w - w // 2, h)}
        for part, roi in boxes.items():
            crops[part].append((f"{name}" if part == "full" else f"{name}_{part}", image, roi))
    models = []
    for part in ("full", "left", "right"):
        for name, image, roi in crops[part]:
            if len(models) == count:
                return models
            try:
                models.append(teach(image, tuple(int(v) for v in roi), name=name,
                                    detector=detector))
            except TooFewKeypointsError:
                continue
    return models


def frames(n: int, *, plain_blocks: bool = False):
    renderer = Renderer(default_intrinsics(), noise_sigma=2.0, rng=1)
    t_cam = home_camera_pose()
    return [renderer.render(World.random(2000 + k, plain_blocks=plain_blocks), t_cam)
            for k in range(n)]


def plain_block_model(detector: DetectorSettings):
    """The plain block taught as benchmarks/light.py teaches it (the shape method)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script, not -m
    from light import teaching_scene

    intr, t_cam = default_intrinsics(), home_camera_pose()
    frame, roi = teaching_scene("plain_block", Renderer(intr, noise_sigma=2.0, rng=0), intr,
                                t_cam)
    return teach(frame, roi, name="plain_block", detector=detector)


def measure(models, detector: DetectorSettings, images) -> dict:
    idf = Identifier(models, detector=detector)
    for img in images[:2]:
        idf.identify(img)
    rows = {s: [] for s in STAGES}
    accepted = []
    for img in images:
        t0, c0 = time.perf_counter(), time.thread_time()
        res = idf.identify(img)
        rows["cpu"].append((time.thread_time() - c0) * 1e3)
        rows["total"].append((time.perf_counter() - t0) * 1e3)
        t = res.timings
        rows["detect"].append(t.detect_ms)
        rows["match"].append(t.match_ms)
        rows["homography"].append(t.homography_ms)
        rows["colour"].append(t.colour_ms)
        accepted.append(len(res.accepted))
    out = {s: {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}
           for s, v in rows.items()}
    out["accepted_per_frame"] = float(np.mean(accepted))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detector", type=str.upper, choices=DETECTORS + ("ALL",), default="SURF")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--models", default="1,5,20", help="model counts, comma-separated")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--texture-poor", action="store_true",
                    help="frames with the plain blocks, and the row 4 feature models + 1 "
                         "texture-poor")
    args = ap.parse_args(argv)
    policy = thread_policy.apply("vision")  # as the console's identification process
    counts = [int(c) for c in args.models.split(",")]
    dets = DETECTORS if args.detector == "ALL" else (args.detector,)
    images = frames(args.frames, plain_blocks=args.texture_poor)
    results = {}
    load = os.getloadavg()
    for name in dets:
        det = DetectorSettings.of(name)
        pool = teach_models(det, max(counts))
        for c in counts:
            if c > len(pool):
                print(f"{name}: only {len(pool)} models could be taught; skipping {c}")
                continue
            results[f"{name}/{c}"] = measure(pool[:c], det, images)
        if args.texture_poor and len(pool) >= 4:
            results[f"{name}/4+shape"] = measure(pool[:4] + [plain_block_model(det)], det,
                                                 images)
    if args.json:
        print(json.dumps({"frames": args.frames, "loadavg": load, "results": results}, indent=2))
        return 0
    print(f"{args.frames} frames 640x480, thread policy 'vision': BLAS "
          f"{'/'.join(str(p['threads']) for p in policy['blas'])}, OpenCV {policy['opencv']}, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (2 cores)")
    print(f"{'detector/models':<16}" + "".join(f"{s + ' med/p95 ms':>22}" for s in STAGES)
          + f"{'accepted':>10}")
    for key, r in results.items():
        cells = "".join(f"{r[s]['median']:>13.1f} /{r[s]['p95']:>6.1f}" for s in STAGES)
        print(f"{key:<16}{cells}{r['accepted_per_frame']:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
