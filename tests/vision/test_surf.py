"""Tests of services.vision.surf.Surf on images the tests make themselves.

Acceptance levels are those of OpenCV's own SURF invariance tests
(opencv_contrib xfeatures2d test_rotation_and_scale_invariance): rotation - matched
keypoints >= 0.40 of the reference ones and angle error < 15 deg for >= 0.76 of them;
scale - matched >= 0.64 and size ratio > 0.8 for >= 0.84 of them; descriptors - correct
nearest neighbours >= 0.83 under rotation and >= 0.70 under scale.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.vision.surf import Surf

THRESHOLD = 400.0


# ----------------------------------------------------------------------------------
# synthetic images
# ----------------------------------------------------------------------------------

def texture(size: int = 400, seed: int = 1) -> np.ndarray:
    """Seeded multi-scale texture: Gaussian blobs of random size, sign and position on
    smoothed noise; uint8 (size, size)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size), np.float32)
    for cell in (6, 12, 24):  # band-limited noise at three scales
        n = size // cell + 2
        noise = rng.normal(0.0, 1.0, (n, n)).astype(np.float32)
        img += 18.0 * cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    for _ in range(int(size * size / 900)):
        cx, cy = rng.uniform(0, size, 2)
        sig = rng.uniform(2.0, 9.0)
        amp = rng.choice([-1.0, 1.0]) * rng.uniform(40, 90)
        r = int(4 * sig)
        x0, x1 = max(0, int(cx) - r), min(size, int(cx) + r + 1)
        y0, y1 = max(0, int(cy) - r), min(size, int(cy) + r + 1)
        d2 = (xx[y0:y1, x0:x1] - cx) ** 2 + (yy[y0:y1, x0:x1] - cy) ** 2
        img[y0:y1, x0:x1] += amp * np.exp(-d2 / (2 * sig * sig))
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return np.clip(img + 128.0, 0, 255).astype(np.uint8)


def blobs(sigmas=(2.5, 3.5, 5.0, 7.0), size: int = 480):
    """Isolated Gaussian blobs on a flat background: a row per sigma, alternately
    bright and dark. Returns (image, list of (x, y, sigma, bright))."""
    img = np.full((size, size), 128.0, np.float32)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    truth = []
    step = size / (len(sigmas) + 1)
    for i, sig in enumerate(sigmas):
        for j in range(3):
            cx = step * (j + 1) * (len(sigmas) + 1) / 4 + 0.3 * j
            cy = step * (i + 1) + 0.25
            bright = (i + j) % 2 == 0
            amp = 100.0 if bright else -100.0
            img += amp * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sig * sig))
            truth.append((cx, cy, sig, bright))
    return np.clip(img, 0, 255).astype(np.uint8), truth


# ----------------------------------------------------------------------------------
# keypoint correspondence helpers
# ----------------------------------------------------------------------------------

def kp_array(kps) -> np.ndarray:
    return np.array([(k.pt[0], k.pt[1], k.size, k.angle) for k in kps], np.float64).reshape(-1, 4)


def transform_kp(kp: cv2.KeyPoint, A: np.ndarray, scale: float) -> cv2.KeyPoint:
    """Map a keypoint through the 2x3 affine A (similarity with the given scale)."""
    x, y = kp.pt
    p = A @ np.array([x, y, 1.0])
    t = math.radians(kp.angle)
    d = A[:, :2] @ np.array([math.cos(t), math.sin(t)])
    ang = math.degrees(math.atan2(d[1], d[0])) % 360.0
    return cv2.KeyPoint(float(p[0]), float(p[1]), kp.size * scale, ang, kp.response,
                        kp.octave, kp.class_id)


def angle_diff(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def match_by_overlap(ref, mapped, found):
    """For each mapped reference keypoint, the found keypoint of largest circle
    overlap; returns a list of (ref kp, mapped kp, found kp) with overlap >= 0.5."""
    fa = kp_array(found)
    out = []
    for r, m in zip(ref, mapped, strict=True):
        if len(fa) == 0:
            break
        d = np.hypot(fa[:, 0] - m.pt[0], fa[:, 1] - m.pt[1])
        cand = np.flatnonzero(d < 0.5 * (fa[:, 2] + m.size))
        best, best_ov = None, 0.0
        for j in cand.tolist():
            ov = cv2.KeyPoint.overlap(m, found[j])
            if ov > best_ov:
                best, best_ov = found[j], ov
        if best is not None and best_ov >= 0.5:
            out.append((r, m, best))
    return out


def rotation(size: int, angle: float):
    """2x3 affine rotating about the image centre (cv2 convention)."""
    c = ((size - 1) / 2.0, (size - 1) / 2.0)
    return cv2.getRotationMatrix2D(c, angle, 1.0)


SIZE = 400
RADIUS = SIZE / 2 - 40  # keypoints of the reference inside this disk stay in the rotated image


@pytest.fixture(scope="module")
def ref():
    img = texture(SIZE, seed=3)
    surf = Surf(THRESHOLD)
    kps, desc = surf.detectAndCompute(img)
    a = kp_array(kps)
    c = (SIZE - 1) / 2.0
    inside = np.hypot(a[:, 0] - c, a[:, 1] - c) + 0.5 * a[:, 2] < RADIUS + 20
    kps = [k for k, ok in zip(kps, inside, strict=True) if ok]
    assert len(kps) >= 100, f"texture gives too few keypoints ({len(kps)})"
    return img, kps


ROT_STATS: dict[int, tuple[float, float, float]] = {}
SCALE_STATS: dict[float, tuple[float, float, float]] = {}


# ----------------------------------------------------------------------------------
# invariance (OpenCV's acceptance levels)
# ----------------------------------------------------------------------------------

@pytest.mark.parametrize("angle", list(range(0, 360, 15)))
def test_rotation_invariance(ref, angle):
    img, kps = ref
    A = rotation(SIZE, angle)
    rot = cv2.warpAffine(img, A, (SIZE, SIZE), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT_101)
    surf = Surf(THRESHOLD)
    found, _ = surf.detectAndCompute(rot)
    mapped = [transform_kp(k, A, 1.0) for k in kps]
    matches = match_by_overlap(kps, mapped, found)
    matched = len(matches) / len(kps)
    ang_ok = (np.mean([angle_diff(m.angle, f.angle) < 15.0 for _, m, f in matches])
              if matches else 0.0)
    # descriptors of the same (mapped) keypoints in both images, nearest neighbour
    _, d1 = surf.compute(img, kps)
    kp2, d2 = surf.compute(rot, mapped)
    assert len(kp2) == len(kps)
    nn = cv2.BFMatcher(cv2.NORM_L2).match(d1, d2)
    desc_ok = np.mean([m.queryIdx == m.trainIdx for m in nn])
    ROT_STATS[angle] = (matched, ang_ok, desc_ok)
    print(f"rotation {angle:3d}: matched {matched:.2f}  angle<15deg {ang_ok:.2f}  "
          f"descriptor NN {desc_ok:.2f}  ({len(kps)} reference keypoints)")
    assert matched >= 0.40, f"matched fraction {matched:.2f} < 0.40 at {angle} deg"
    assert ang_ok >= 0.76, f"angle agreement {ang_ok:.2f} < 0.76 at {angle} deg"
    assert desc_ok >= 0.83, f"descriptor NN rate {desc_ok:.2f} < 0.83 at {angle} deg"


@pytest.mark.parametrize("scale", [1.5, 2.0, 2.5])
def test_scale_invariance(scale):
    big = texture(480, seed=5)
    h = int(round(480 / scale))
    small = cv2.resize(big, (h, h), interpolation=cv2.INTER_AREA)
    f = h / 480.0  # exact factor of the resize
    # the big image is cropped by one pixel so that its pyramid blocks do not line up
    # with the small image's pixels (at x2 they would, making the test trivially exact)
    big = np.ascontiguousarray(big[1:, 1:])
    surf = Surf(THRESHOLD)
    k_small, _ = surf.detectAndCompute(small)
    k_big, _ = surf.detectAndCompute(big)
    # map keypoints of the small image into the big one (pixel centres: (x+0.5)/f-0.5,
    # then the crop)
    A = np.array([[1 / f, 0, 0.5 / f - 1.5], [0, 1 / f, 0.5 / f - 1.5]])
    mapped = [transform_kp(k, A, 1 / f) for k in k_small]
    assert len(k_small) >= 30
    matches = match_by_overlap(k_small, mapped, k_big)
    matched = len(matches) / len(k_small)
    ratio_ok = (np.mean([min(m.size, b.size) / max(m.size, b.size) > 0.8 for _, m, b in matches])
                if matches else 0.0)
    # descriptors at corresponding keypoints
    kb, db = surf.compute(big, mapped)
    ks, ds = surf.compute(small, k_small)
    assert len(kb) == len(ks) == len(k_small)
    nn = cv2.BFMatcher(cv2.NORM_L2).match(ds, db)
    desc_ok = np.mean([m.queryIdx == m.trainIdx for m in nn])
    SCALE_STATS[scale] = (matched, ratio_ok, desc_ok)
    print(f"scale {scale}: matched {matched:.2f}  size ratio>0.8 {ratio_ok:.2f}  "
          f"descriptor NN {desc_ok:.2f}  ({len(k_small)} keypoints in the small image)")
    assert matched >= 0.64, f"matched fraction {matched:.2f} < 0.64 at x{scale}"
    assert ratio_ok >= 0.84, f"size agreement {ratio_ok:.2f} < 0.84 at x{scale}"
    assert desc_ok >= 0.70, f"descriptor NN rate {desc_ok:.2f} < 0.70 at x{scale}"


# ----------------------------------------------------------------------------------
# a pattern whose keypoints are known
# ----------------------------------------------------------------------------------

def test_known_blobs():
    img, truth = blobs()
    kps = Surf(100.0).detect(img)
    a = kp_array(kps)
    ratios = []
    for cx, cy, sig, bright in truth:
        d = np.hypot(a[:, 0] - cx, a[:, 1] - cy)
        j = int(np.argmin(d))
        assert d[j] < 1.0, f"blob at ({cx:.1f}, {cy:.1f}) sigma {sig}: nearest keypoint {d[j]:.2f} px away"
        k = kps[j]
        assert k.class_id == (-1 if bright else 1), f"Laplacian sign of blob sigma {sig}"
        ratios.append(k.size / sig)
    ratios = np.array(ratios)
    # s = 1.2 * size / 9 is proportional to the blob's sigma. For a Gaussian blob the
    # box-filter determinant (lobes l0 = L/3, width 2*l0 - 1, box sums over box areas)
    # peaks at s = 0.73 sigma (exact box sums of the blob, evaluated analytically),
    # not at s = sigma as the Gaussian-derivative determinant would.
    assert ratios.std() / ratios.mean() < 0.12, f"size/sigma not constant: {ratios}"
    s_over_sigma = 1.2 / 9 * ratios.mean()
    assert 0.63 < s_over_sigma < 0.83, f"s / sigma = {s_over_sigma:.2f}"
    # nothing else is detected far from the blobs on the flat background
    for k in kps:
        dmin = min(math.hypot(k.pt[0] - cx, k.pt[1] - cy) for cx, cy, _, _ in truth)
        assert dmin < 4 * 7.0, f"spurious keypoint at {k.pt}"


def test_flat_image_has_no_keypoints():
    img = np.full((200, 300), 77, np.uint8)
    kps, desc = Surf().detectAndCompute(img)
    assert kps == ()
    assert desc.shape == (0, 64) and desc.dtype == np.float32
    kps, desc = Surf(extended=True).detectAndCompute(img)
    assert desc.shape == (0, 128)


# ----------------------------------------------------------------------------------
# interface and contract
# ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_texture():
    return texture(240, seed=11)


def test_output_types_and_normalisation(small_texture):
    kps, desc = Surf(THRESHOLD).detectAndCompute(small_texture)
    assert isinstance(kps, tuple) and len(kps) > 20
    assert all(isinstance(k, cv2.KeyPoint) for k in kps)
    assert desc.dtype == np.float32 and desc.shape == (len(kps), 64)
    np.testing.assert_allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-5)
    for k in kps:
        assert 0.0 <= k.angle < 360.0
        assert k.class_id in (-1, 1)
        assert k.response > THRESHOLD
        assert k.size >= 9.0
        assert 0 <= k.pt[0] < 240 and 0 <= k.pt[1] < 240


def test_extended_and_upright(small_texture):
    kps, desc = Surf(THRESHOLD, extended=True).detectAndCompute(small_texture)
    assert desc.shape == (len(kps), 128) and desc.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-5)
    s = Surf(THRESHOLD, upright=True)
    kps_u, desc_u = s.detectAndCompute(small_texture)
    assert len(kps_u) == len(kps)
    assert all(k.angle == 0.0 for k in kps_u)
    assert s.descriptorSize() == 64 and Surf(extended=True).descriptorSize() == 128
    assert s.descriptorType() == cv2.CV_32F and s.defaultNorm() == cv2.NORM_L2


def test_input_not_modified_and_deterministic(small_texture):
    img = small_texture.copy()
    img.flags.writeable = False
    mask = np.full(img.shape, 255, np.uint8)
    mask[:, :60] = 0
    mask_copy = mask.copy()
    s = Surf(THRESHOLD)
    k1, d1 = s.detectAndCompute(img, mask)
    k2, d2 = s.detectAndCompute(img, mask)
    np.testing.assert_array_equal(img, small_texture)
    np.testing.assert_array_equal(mask, mask_copy)
    assert [k.pt for k in k1] == [k.pt for k in k2]
    np.testing.assert_array_equal(d1, d2)
    assert all(round(k.pt[0]) >= 60 for k in k1)


def test_colour_input_matches_grey(small_texture):
    bgr = cv2.cvtColor(small_texture, cv2.COLOR_GRAY2BGR)
    bgra = cv2.cvtColor(small_texture, cv2.COLOR_GRAY2BGRA)
    s = Surf(THRESHOLD)
    kg, dg = s.detectAndCompute(small_texture)
    for im in (bgr, bgra):
        kc, dc = s.detectAndCompute(im)
        assert [k.pt for k in kc] == [k.pt for k in kg]
        np.testing.assert_allclose(dc, dg, atol=1e-6)


def test_detect_compute_agree_with_detect_and_compute(small_texture):
    s = Surf(THRESHOLD)
    kd = s.detect(small_texture)
    kc, dc = s.compute(small_texture, kd)
    ka, da = s.detectAndCompute(small_texture)
    assert [k.pt for k in kd] == [k.pt for k in ka]
    np.testing.assert_allclose([k.angle for k in kc], [k.angle for k in ka], atol=1e-4)
    np.testing.assert_allclose(dc, da, atol=1e-5)
    kp, dp = s.detectAndCompute(small_texture, None, useProvidedKeypoints=True, keypoints=kd)
    np.testing.assert_allclose(dp, da, atol=1e-5)
    # order of given keypoints is kept
    rev = list(kd)[::-1]
    kr, dr = s.compute(small_texture, rev)
    np.testing.assert_allclose(dr, dc[::-1], atol=1e-5)


def test_threshold_monotonic_and_setters(small_texture):
    s = Surf(100.0)
    n100 = len(s.detect(small_texture))
    s.setHessianThreshold(1000.0)
    assert s.getHessianThreshold() == 1000.0
    n1000 = len(s.detect(small_texture))
    assert n100 > n1000 > 0
    s.setNOctaves(1)
    assert s.getNOctaves() == 1
    assert all(k.octave == 0 for k in s.detect(small_texture))
    s.setNOctaveLayers(2)
    assert s.getNOctaveLayers() == 2
    s.setExtended(True)
    s.setUpright(True)
    assert s.getExtended() and s.getUpright()


# ----------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------

@pytest.mark.parametrize("image, words", [
    (np.zeros((50, 50), np.float32), ["dtype float32", "(50, 50)"]),
    (np.zeros((50, 50), np.uint16), ["dtype uint16"]),
    (np.zeros((2, 50, 50, 3), np.uint8), ["shape (2, 50, 50, 3)"]),
    (np.zeros((50, 50, 2), np.uint8), ["shape (50, 50, 2)"]),
    (np.zeros((50,), np.uint8), ["shape (50,)"]),
    (np.zeros((0, 50), np.uint8), ["empty", "(0, 50)"]),
    (np.zeros((50, 0, 3), np.uint8), ["empty", "(50, 0, 3)"]),
    ([[1, 2], [3, 4]], ["type list"]),
    (None, ["type NoneType"]),
])
def test_bad_images(image, words):
    s = Surf()
    for call in (lambda: s.detect(image), lambda: s.detectAndCompute(image),
                 lambda: s.compute(image, [])):
        with pytest.raises(ValueError) as e:
            call()
        for w in words:
            assert w in str(e.value), f"{w!r} not in {e.value!s}"


@pytest.mark.parametrize("mask, words", [
    (np.zeros((40, 50), np.uint8), ["(50, 50)", "shape (40, 50)"]),
    (np.zeros((50, 50), np.float32), ["dtype float32"]),
    (np.zeros((50, 50, 1), np.uint8), ["shape (50, 50, 1)"]),
    ([[0]], ["type list"]),
])
def test_bad_masks(mask, words):
    img = np.zeros((50, 50), np.uint8)
    with pytest.raises(ValueError) as e:
        Surf().detect(img, mask)
    for w in words:
        assert w in str(e.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"hessian_threshold": -1.0}, ["hessian_threshold", "-1.0"]),
    ({"hessian_threshold": float("nan")}, ["hessian_threshold", "nan"]),
    ({"hessian_threshold": float("inf")}, ["hessian_threshold", "inf"]),
    ({"hessian_threshold": "high"}, ["hessian_threshold", "'high'"]),
    ({"n_octaves": 0}, ["n_octaves", "0"]),
    ({"n_octaves": 2.5}, ["n_octaves", "2.5"]),
    ({"n_octave_layers": 0}, ["n_octave_layers", "0"]),
    ({"n_octave_layers": -3}, ["n_octave_layers", "-3"]),
])
def test_bad_parameters(kwargs, words):
    with pytest.raises(ValueError) as e:
        Surf(**kwargs)
    for w in words:
        assert w in str(e.value)


def test_bad_keypoints():
    img = texture(120, seed=2)
    with pytest.raises(ValueError, match="cv2.KeyPoint"):
        Surf().compute(img, [(1.0, 2.0)])
    # degenerate keypoints are dropped, as OpenCV drops those it cannot describe
    kps, desc = Surf().compute(img, [cv2.KeyPoint(10, 10, 0), cv2.KeyPoint(60, 60, 20),
                                     cv2.KeyPoint(-30, 50, 20), cv2.KeyPoint(50, 130, 20),
                                     cv2.KeyPoint(float("nan"), 5, 20)])
    assert len(kps) == 1 and desc.shape == (1, 64)
    assert kps[0].pt == (60.0, 60.0)
    # keypoints larger than the image and than every octave are still described
    kps, desc = Surf(n_octaves=1).compute(img, [cv2.KeyPoint(60, 60, 150)])
    assert desc.shape == (1, 64) and abs(np.linalg.norm(desc) - 1) < 1e-5
