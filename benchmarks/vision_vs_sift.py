"""Identifying 5 models in a frame against OpenCV SIFT's detectAndCompute on the same
frame, in the same run, and where identification's time goes.

Usage::

    python benchmarks/vision_vs_sift.py [--frames 20] [--models 5] [--rounds 3]

Frames and models are those of ``benchmarks/identify.py`` (sim frames at the home pose
with both clips and three distractors; models taught from rendered teaching scenes).
The process runs with the vision process's thread policy (``services.thread_policy``,
role "vision": one BLAS thread, one OpenCV thread), as the console's identification
process does. For every frame, ``Identifier.identify`` (colour frame) and
``cv2.SIFT.detectAndCompute`` (the same frame in grey, as ``detect_features`` gives it
to a detector) take turns, so load from other jobs falls on both alike; each is timed
by wall clock and by this process's CPU time. Prints medians, the ratios, the load
average, and the stages: SURF's detection (Hessian pyramid, extrema) and description,
then matching, homographies and colour summed over the models.

A script: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from services import thread_policy  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--models", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3, help="passes over the frames")
    args = ap.parse_args(argv)
    policy = thread_policy.apply("vision")

    from identify import frames, teach_models

    from services.vision.features import DetectorSettings, to_gray
    from services.vision.identify import Identifier

    det = DetectorSettings.of("SURF")
    models = teach_models(det, args.models)
    images = frames(args.frames)
    idf = Identifier(models, detector=det)
    sift = cv2.SIFT_create()
    surf = idf._detector   # the identifier's own Surf, for its detect/describe split
    for img in images[:2]:
        idf.identify(img)
        sift.detectAndCompute(to_gray(img), None)
    rows: dict[str, list[float]] = {k: [] for k in (
        "ident_wall", "ident_cpu", "sift_wall", "sift_cpu", "surf_detect", "surf_describe",
        "match", "homography", "colour", "ratio_wall", "ratio_cpu")}
    loads = []
    for r in range(args.rounds):
        for k, img in enumerate(images):
            order = ("ident", "sift") if (k + r) % 2 == 0 else ("sift", "ident")
            got = {}
            for what in order:
                t0, c0 = time.perf_counter(), time.process_time()
                if what == "ident":
                    res = idf.identify(img)
                else:
                    sift.detectAndCompute(to_gray(img), None)
                got[what] = ((time.perf_counter() - t0) * 1e3,
                             (time.process_time() - c0) * 1e3)
            rows["ident_wall"].append(got["ident"][0])
            rows["ident_cpu"].append(got["ident"][1])
            rows["sift_wall"].append(got["sift"][0])
            rows["sift_cpu"].append(got["sift"][1])
            rows["ratio_wall"].append(got["ident"][0] / got["sift"][0])
            rows["ratio_cpu"].append(got["ident"][1] / got["sift"][1])
            rows["surf_detect"].append(surf.last_timing["detect"] * 1e3)
            rows["surf_describe"].append(surf.last_timing["describe"] * 1e3)
            rows["match"].append(res.timings.match_ms)
            rows["homography"].append(res.timings.homography_ms)
            rows["colour"].append(res.timings.colour_ms)
        loads.append(os.getloadavg()[0])

    def med(k):
        return float(np.median(rows[k]))

    pools = ", ".join(f"{p['library']} {p['threads']}" for p in policy["blas"])
    print(f"{len(images)} sim frames 640x480 x {args.rounds} rounds, {len(models)} models "
          f"({', '.join(m.name for m in models)})")
    print(f"thread policy 'vision': BLAS pools {pools}; OpenCV {policy['opencv']}; "
          f"load average {min(loads):.2f}..{max(loads):.2f} (2 cores)")
    print(f"{'':<28}{'wall ms':>9}{'CPU ms':>9}")
    print(f"{'identify, ' + str(len(models)) + ' models':<28}{med('ident_wall'):9.1f}"
          f"{med('ident_cpu'):9.1f}")
    print(f"{'SIFT detectAndCompute':<28}{med('sift_wall'):9.1f}{med('sift_cpu'):9.1f}")
    print(f"{'ratio (median per frame)':<28}{med('ratio_wall'):9.3f}{med('ratio_cpu'):9.3f}")
    print("where identification's wall time goes (median ms): "
          f"SURF detect {med('surf_detect'):.1f}, SURF describe {med('surf_describe'):.1f}, "
          f"match {med('match'):.1f}, homography {med('homography'):.1f}, "
          f"colour {med('colour'):.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
