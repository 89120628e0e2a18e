"""Benchmark of services.vision.surf.Surf against OpenCV's SIFT and ORB on the Oxford
affine sequences (plus iguazu), and its single-threaded speed on a 640x480 image.

Usage::

    python benchmarks/surf.py DATA_DIR [--threshold 400] [--json]

DATA_DIR holds one folder per sequence with img1..img6 (png/ppm/pgm) and H1to2p..H1to6p.
The data are read in place, never copied. This is a script: it prints figures, it does
not assert anything.

Definitions (pairs img1 -> imgK, K = 2..6, ground-truth homography H = H1toKp):

* common region: img1 keypoints whose projection by H lies inside imgK, and imgK
  keypoints whose back-projection by H^-1 lies inside img1; n = min of the two counts.
* repeatability: one-to-one (mutual nearest) pairs of projected img1 / imgK keypoint
  positions (common region only) closer than 3 px, over n.
* matching score: ratio-test (0.8) 2-NN descriptor matches (all keypoints of img1 against
  all of imgK) that are correct, i.e. the img1 keypoint lies in the common region and its
  projection is within 3 px of the matched imgK keypoint, over n.
* homography success: cv2.findHomography(RANSAC, 3 px) on those ratio-test matches maps
  img1's four corners with a mean error under 5 px against H.

Quality figures use the images at their original size (no resizing). Timing uses
graf/img1 resized to 640x480 (INTER_AREA), the vision process's thread policy
(services.thread_policy: one BLAS thread, one OpenCV thread), median wall and CPU time
of 15 runs after 2 warm-up runs; the methods take turns run by run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from services import thread_policy  # noqa: E402
from services.vision.surf import Surf  # noqa: E402

SEQUENCES = ["graf", "wall", "boat", "bark", "bikes", "trees", "leuven", "ubc", "iguazu"]
EXTS = (".png", ".ppm", ".pgm", ".jpg")


def read_image(folder: Path, stem: str) -> np.ndarray:
    for e in EXTS:
        p = folder / f"{stem}{e}"
        if p.exists():
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                return img
    raise FileNotFoundError(f"no {stem}.(png|ppm|pgm) in {folder}")


def project(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    if len(pts) == 0:
        return pts.reshape(0, 2)
    q = np.c_[pts, np.ones(len(pts))] @ H.T
    return q[:, :2] / q[:, 2:3]


def inside(pts: np.ndarray, shape) -> np.ndarray:
    h, w = shape[:2]
    return (pts[:, 0] >= 0) & (pts[:, 0] <= w - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= h - 1)


def nearest(a: np.ndarray, b: np.ndarray):
    """For each row of a (N, 2), index of and distance to the nearest row of b."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros(len(a), np.int64), np.full(len(a), np.inf)
    m = cv2.BFMatcher(cv2.NORM_L2).match(a.astype(np.float32), b.astype(np.float32))
    idx = np.array([x.trainIdx for x in m], np.int64)
    dist = np.linalg.norm(a - b[idx], axis=1)
    return idx, dist


def evaluate_pair(kp1, d1, kp2, d2, H, shape1, shape2, norm) -> dict:
    p1 = np.array([k.pt for k in kp1], np.float64).reshape(-1, 2)
    p2 = np.array([k.pt for k in kp2], np.float64).reshape(-1, 2)
    p1h = project(H, p1)
    p2b = project(np.linalg.inv(H), p2)
    c1 = inside(p1h, shape2)
    c2 = inside(p2b, shape1)
    n = int(min(c1.sum(), c2.sum()))
    res = {"n1": len(kp1), "n2": len(kp2), "n_common": n}
    if n == 0:
        return {**res, "repeatability": 0.0, "matching_score": 0.0, "homography_ok": False,
                "corner_error": float("inf"), "n_matches": 0}
    a = p1h[c1]
    b = p2[c2]
    i12, dist = nearest(a, b)
    i21, _ = nearest(b, a)
    mutual = (i21[i12] == np.arange(len(a))) & (dist < 3.0)
    res["repeatability"] = float(mutual.sum()) / n
    # descriptor matching, ratio test 0.8
    good = []
    if d1 is not None and d2 is not None and len(d1) >= 2 and len(d2) >= 2:
        bf = cv2.BFMatcher(norm)
        for m in bf.knnMatch(d1, d2, k=2):
            if len(m) == 2 and m[0].distance < 0.8 * m[1].distance:
                good.append(m[0])
    qi = np.array([m.queryIdx for m in good], np.int64)
    ti = np.array([m.trainIdx for m in good], np.int64)
    if len(good):
        err = np.linalg.norm(p1h[qi] - p2[ti], axis=1)
        correct = (err < 3.0) & c1[qi]
        res["matching_score"] = float(correct.sum()) / n
    else:
        res["matching_score"] = 0.0
    res["n_matches"] = len(good)
    ok, cerr = False, float("inf")
    if len(good) >= 4:
        Hest, _ = cv2.findHomography(p1[qi], p2[ti], cv2.RANSAC, 3.0)
        if Hest is not None:
            h, w = shape1[:2]
            corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
            cerr = float(np.linalg.norm(project(Hest, corners) - project(H, corners), axis=1).mean())
            ok = cerr < 5.0
    res["homography_ok"] = bool(ok)
    res["corner_error"] = cerr
    return res


def make_methods(threshold: float):
    return {
        "Surf": (Surf(hessian_threshold=threshold), cv2.NORM_L2),
        "SIFT": (cv2.SIFT_create(), cv2.NORM_L2),
        "ORB": (cv2.ORB_create(nfeatures=2000), cv2.NORM_HAMMING),
    }


def timing(data: Path, threshold: float, runs: int = 15) -> dict:
    """Median single-thread ``detectAndCompute`` time per method. The methods take
    turns, run by run, so that a change in the machine's state (another job, the CPU's
    clock) falls on all of them alike and the ratios compare like with like."""
    img = read_image(data / "graf", "img1")
    img = cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)
    methods = make_methods(threshold)
    ts = {name: [] for name in methods}
    cpu = {name: [] for name in methods}
    td, tc = [], []
    kps = {}
    for i in range(runs + 2):
        for name, (det, _) in methods.items():
            t0, c0 = time.perf_counter(), time.process_time()
            kps[name], _ = det.detectAndCompute(img, None)
            t, c = time.perf_counter() - t0, time.process_time() - c0
            if i >= 2:  # two warm-up runs
                ts[name].append(t)
                cpu[name].append(c)
                if name == "Surf":
                    td.append(det.last_timing["detect"])
                    tc.append(det.last_timing["describe"])
    out = {name: {"median_ms": 1e3 * float(np.median(ts[name])),
                  "cpu_median_ms": 1e3 * float(np.median(cpu[name])),
                  "keypoints": len(kps[name])} for name in methods}
    out["Surf"]["detect_ms"] = 1e3 * float(np.median(td))
    out["Surf"]["describe_ms"] = 1e3 * float(np.median(tc))
    for name in out:
        out[name]["ratio_to_sift"] = out[name]["median_ms"] / out["SIFT"]["median_ms"]
    out["loadavg"] = os.getloadavg()[0]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_dir", type=Path)
    ap.add_argument("--threshold", type=float, default=400.0, help="Surf hessian threshold")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--sequences", nargs="*", default=SEQUENCES)
    args = ap.parse_args(argv)
    data: Path = args.data_dir
    policy = thread_policy.apply("vision")  # as the console's identification process

    methods = make_methods(args.threshold)
    results: dict = {m: {} for m in methods}
    for seq in args.sequences:
        folder = data / seq
        img1 = read_image(folder, "img1")
        feats1 = {m: d.detectAndCompute(img1, None) for m, (d, _) in methods.items()}
        for k in range(2, 7):
            imgk = read_image(folder, f"img{k}")
            H = np.loadtxt(folder / f"H1to{k}p")
            for m, (d, norm) in methods.items():
                kpk, dk = d.detectAndCompute(imgk, None)
                kp1, d1 = feats1[m]
                results[m][f"{seq}/1-{k}"] = evaluate_pair(
                    kp1, d1, kpk, dk, H, img1.shape, imgk.shape, norm)

    summary = {}
    for m, pairs in results.items():
        rep = [r["repeatability"] for r in pairs.values()]
        ms = [r["matching_score"] for r in pairs.values()]
        ok = sum(r["homography_ok"] for r in pairs.values())
        summary[m] = {"mean_repeatability": float(np.mean(rep)), "mean_matching_score": float(np.mean(ms)),
                      "homographies_ok": int(ok), "pairs": len(pairs)}
    tim = timing(data, args.threshold)

    if args.json:
        print(json.dumps({"threshold": args.threshold, "pairs": results, "summary": summary,
                          "timing_640x480": tim}, indent=1))
        return 0

    print(f"Surf(hessian_threshold={args.threshold:g}) vs OpenCV {cv2.__version__} SIFT and "
          "ORB(nfeatures=2000); images at original size (not resized)")
    names = list(methods)
    hdr = f"{'pair':<12}" + "".join(f"| {m:^29} " for m in names)
    print(hdr)
    print(f"{'':<12}" + "".join(f"| {'kp1/kp2':>11} {'rep':>5} {'match':>5} {'H':>3} " for _ in names))
    for pair in results[names[0]]:
        line = f"{pair:<12}"
        for m in names:
            r = results[m][pair]
            line += (f"| {r['n1']:>5}/{r['n2']:<5} {r['repeatability']:5.2f} {r['matching_score']:5.2f} "
                     f"{'ok' if r['homography_ok'] else '--':>3} ")
        print(line)
    print()
    for m in names:
        s = summary[m]
        print(f"{m:<5} mean repeatability {s['mean_repeatability']:.3f}  mean matching score "
              f"{s['mean_matching_score']:.3f}  homographies ok {s['homographies_ok']}/{s['pairs']}")
    print()
    print(f"detectAndCompute on graf/img1 at 640x480, thread policy 'vision' (BLAS "
          f"{'/'.join(str(p['threads']) for p in policy['blas'])}, OpenCV {policy['opencv']}), "
          f"median of 15 runs, load average {tim['loadavg']:.2f} (2 cores):")
    for m in names:
        t = tim[m]
        extra = ""
        if m == "Surf":
            extra = f"  (detect {t['detect_ms']:.1f} ms + describe {t['describe_ms']:.1f} ms)"
        print(f"  {m:<5} {t['median_ms']:7.1f} ms wall {t['cpu_median_ms']:7.1f} ms CPU  "
              f"{t['ratio_to_sift']:5.2f} x SIFT  "
              f"{t['keypoints']:5d} keypoints{extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
