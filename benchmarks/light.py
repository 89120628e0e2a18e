"""Identification under the simulated cell's light conditions (issue 12's figures).

Usage::

    python benchmarks/light.py [--scenes 50] [--json]

The yellow clip, the white clip, the plain (magenta) block and the plain white block
are each taught once at the default light, from a rendered teaching scene (the object
alone, square to the image, boxed 3 px inside its top face, as ``gripsight pick --sim``
teaches). Then, for every light condition, ``--scenes`` seeded scenes (seeds 1000...:
both clips, three distractors and the two plain blocks at random positions and yaws
0-360 deg) are rendered by services.sim under that light and identified with the four
models together (one Identifier, as the console runs them). Conditions: exposure 0.6,
1.0, 1.4; white balance 3200 K, 5500 K, 7500 K (the light at 5500 K); auto white
balance drifting by up to 6 % (each scene at a random time of the drift).

A model is "accepted on" an object when an accepted detection's centre lies within
10 px of the object's true top-face centre. The table gives, per condition, the yellow
model accepted on the yellow clip / on the white clip, the white model on the white
clip / on the yellow clip, each plain block's model on its block, and accepted
detections on nothing of theirs. A script: it prints figures, asserts nothing.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from services.sim.light import Light  # noqa: E402
from services.sim.render import Renderer, project_point  # noqa: E402
from services.sim.world import World, default_intrinsics, home_camera_pose  # noqa: E402
from services.vision.identify import DEFAULT_DETECTOR, Identifier  # noqa: E402
from services.vision.models import teach  # noqa: E402

TARGETS = ("yellow_clip", "white_clip", "plain_block", "plain_white_block")
CONDITIONS = {
    "exposure 0.6": Light(exposure=0.6),
    "exposure 1.0": Light(),
    "exposure 1.4": Light(exposure=1.4),
    "white balance 3200 K": Light(white_balance_k=3200.0),
    "white balance 5500 K": Light(white_balance_k=5500.0),
    "white balance 7500 K": Light(white_balance_k=7500.0),
    "auto white balance drifting 6 %": Light(awb_drift=0.06),
}
NEAR_PX = 10.0


def top_face_box(world: World, name: str, intr, t_cam, *, inset_px: int = 3):
    """(x, y, w, h) of an object's top face in the image, ``inset_px`` inside it."""
    o = world.get(name)
    t = world.object_matrix(o)
    hw, hl = o.width_mm / 2, o.length_mm / 2
    px = np.array([project_point(intr, t_cam, t[:3, :3] @ np.array([x, y, o.height_mm])
                                 + t[:3, 3])
                   for x, y in ((-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl))])
    x0, y0 = np.ceil(px.min(0) + inset_px).astype(int)
    x1, y1 = np.floor(px.max(0) - inset_px).astype(int)
    return int(x0), int(y0), int(x1 - x0), int(y1 - y0)


def teaching_scene(name: str, renderer: Renderer, intr, t_cam, *, light: Light | None = None):
    """(frame, box) of ``name`` alone in the middle of the home view, square to it, under
    ``light`` (the default light when omitted)."""
    light = light or Light()
    world = World.random(0, plain_blocks=True)
    for other in [o.name for o in world.objects if o.name != name]:
        world.remove(other)
    world.place(name, 420.0, 0.0, 0.0)
    return (renderer.render(world, t_cam, gains=light.gains_at(0.0)),
            top_face_box(world, name, intr, t_cam))


def top_centres(world: World, intr, t_cam) -> dict:
    return {o.name: np.array(project_point(intr, t_cam, world.object_matrix(o)[:3, 3]
                                           + (0.0, 0.0, o.height_mm)))
            for o in world.objects}


def run(scenes: int) -> dict:
    cv2.setNumThreads(1)
    intr, t_cam = default_intrinsics(), home_camera_pose()
    renderer = Renderer(intr, noise_sigma=2.0, rng=0)
    models = []
    for name in TARGETS:
        frame, roi = teaching_scene(name, renderer, intr, t_cam)
        models.append(teach(frame, roi, name=name, detector=DEFAULT_DETECTOR))
    idf = Identifier(models, detector=DEFAULT_DETECTOR)
    rng = np.random.default_rng(12)
    out = {"models": {m.name: {"method": m.method, "keypoints": m.n_keypoints} for m in models},
           "conditions": {}}
    for cname, light in CONDITIONS.items():
        counts = {f"{m}@{o}": 0 for m in TARGETS for o in TARGETS}
        counts["stray"] = 0
        ms = []
        for seed in range(1000, 1000 + scenes):
            world = World.random(seed, plain_blocks=True)
            frame = renderer.render(world, t_cam, gains=light.gains_at(rng.uniform(0, 600)))
            truth = top_centres(world, intr, t_cam)
            t0 = time.perf_counter()
            res = idf.identify(frame)
            ms.append((time.perf_counter() - t0) * 1e3)
            hit = set()
            for d in res.accepted:
                near = [n for n in TARGETS if np.hypot(*(d.centre - truth[n])) < NEAR_PX]
                if near:
                    hit.add(f"{d.model_name}@{near[0]}")
                else:
                    counts["stray"] += 1
            for k in hit:
                counts[k] += 1
        counts["median_identify_ms"] = round(float(np.median(ms)), 1)
        out["conditions"][cname] = counts
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    load = os.getloadavg()
    t0 = time.perf_counter()
    res = run(args.scenes)
    res["loadavg"], res["wall_s"] = load, round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    n = args.scenes
    print(f"{n} scenes per condition, SURF, 4 models together; load average at start "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (2 cores); wall {res['wall_s']} s")
    print("models: " + ", ".join(f"{k} ({v['method']}, {v['keypoints']} kp)"
                                 for k, v in res["models"].items()))
    cols = [("yellow@yellow", "yellow_clip@yellow_clip"), ("yellow@white", "yellow_clip@white_clip"),
            ("white@white", "white_clip@white_clip"), ("white@yellow", "white_clip@yellow_clip"),
            ("plain@plain", "plain_block@plain_block"),
            ("pwhite@pwhite", "plain_white_block@plain_white_block"), ("stray", "stray"),
            ("ms", "median_identify_ms")]
    print(f"{'condition':<33}" + "".join(f"{c:>15}" for c, _ in cols))
    for cname, c in res["conditions"].items():
        cells = "".join(f"{c[k]:>15}" if k in ("stray", "median_identify_ms")
                        else f"{c[k]:>11}/{n:<3}" for _, k in cols)
        print(f"{cname:<33}{cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
