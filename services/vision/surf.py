"""SURF (Speeded-Up Robust Features), implemented from the paper, as a drop-in for
OpenCV's ``cv2.xfeatures2d.SURF`` (which PyPI's OpenCV builds leave out as "nonfree").

Reference: H. Bay, A. Ess, T. Tuytelaars, L. Van Gool, "Speeded-Up Robust Features
(SURF)", Computer Vision and Image Understanding 110(3), 2008 (CVIU); first published as
H. Bay, T. Tuytelaars, L. Van Gool, "SURF: Speeded Up Robust Features", ECCV 2006.
Section numbers below refer to the CVIU paper.

Only numpy and OpenCV primitives are used (``cv2.sepFilter2D`` for the separable box
filters, ``cv2.dilate``, ``cv2.remap``, ``cv2.resize``, ``cv2.phase`` ...); every step
is a whole-image or all-keypoints-at-once vectorised pass, never a per-keypoint Python
loop. Scratch arrays are kept per ``Surf`` instance and thread and reused between calls:
fresh multi-megabyte arrays cost page faults that, measured, nearly double the run time.

Conventions (chosen to match OpenCV's SURF so its users need not re-tune):

* Responses are computed on 0-255 intensities; each box sum is divided by that box's
  own area (as OpenCV does; the paper, §3.3, normalises "with respect to the mask
  size") and the detector response is ``det = Dxx*Dyy - (0.9*Dxy)**2`` (§3.2, eq. (4)).
  ``hessian_threshold`` is compared with that ``det``, so a threshold means what it
  means to OpenCV's SURF (at 400 a 640x480 photo gives some 1000-2500 keypoints).
  Note: per-box normalisation weights Dxy by ``(2*l0 - 1) / l0`` relative to the paper's
  single mask-size factor; we follow OpenCV for threshold compatibility.
* Scale space as OpenCV's parameters mean it: octave ``o`` (0-based) evaluates
  ``n_octave_layers + 2`` filters of side ``L = (9 + 6*k) * 2**o``, ``k = 0 ...
  n_octave_layers + 1``, sampled every ``2**o`` pixels; maxima are sought in the inner
  ``n_octave_layers`` layers (§3.3).
* ``KeyPoint.size`` is the (interpolated) filter side ``L`` - as in OpenCV's SURF - so
  the keypoint's scale is ``s = 1.2 * size / 9`` (§3.3: a 9x9 filter has ``s = 1.2``)
  and its circle (diameter ``size = 7.5 s``) is what ``cv2.KeyPoint.overlap`` compares.
* ``KeyPoint.angle`` is the dominant orientation in degrees in ``[0, 360)``, measured in
  image coordinates (x right, y down), i.e. ``atan2(sum dy, sum dx)``; upright
  (U-SURF) keypoints get ``angle = 0.0``.
* ``KeyPoint.response`` is the Hessian determinant at the detected sample,
  ``KeyPoint.octave`` the octave index, ``KeyPoint.class_id`` the sign of the
  Laplacian (trace of the Hessian, §4.3): ``+1`` for a dark blob on a bright background,
  ``-1`` for a bright blob on a dark one.
* Descriptors are float32 ``(N, 64)`` (``(N, 128)`` extended), each row of unit L2 norm
  (a row stays zero only if every Haar response in its window is zero). With no
  keypoints an empty ``(0, 64)`` / ``(0, 128)`` float32 array is returned, where
  OpenCV returns ``None``.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Surf"]

# Interpolated extrema whose offset exceeds this (in sample units, any of x, y, scale)
# are rejected (§3.4, after Brown & Lowe 2002).
_MAX_OFFSET = 1.0
# Sliding orientation window (§4.1): pi/3 wide, moved in steps of 360/_ORI_BINS degrees.
_ORI_BINS = 72
_ORI_WINDOW = _ORI_BINS // 6
# Haar-response maps for a wavelet of side r (full-resolution pixels) are sampled from
# pyramid level o with r / 2**o in [_MAP_LO, 2*_MAP_LO): the map's grid is then at least
# _MAP_LO times finer than the wavelet, and the wavelet side is rounded to whole level
# pixels (relative error <= 1 / (2*_MAP_LO)).
_MAP_LO = 3.0
# Interpolation of the response maps at the (rotated, sub-pixel) sample points.
_INTERP = cv2.INTER_LINEAR


# ----------------------------------------------------------------------------------
# input checking
# ----------------------------------------------------------------------------------

def _what(a: object) -> str:
    if isinstance(a, np.ndarray):
        return f"dtype {a.dtype}, shape {a.shape}"
    return f"type {type(a).__name__}"


def _as_gray(image: object) -> np.ndarray:
    """Return a C-contiguous uint8 (H, W) grey view/copy of ``image``; never modifies it.

    Accepts uint8 (H, W), (H, W, 1), BGR (H, W, 3) and BGRA (H, W, 4).
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy.ndarray of uint8, got {_what(image)}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must have dtype uint8, got {_what(image)}")
    if image.ndim == 3 and image.shape[2] in (1, 3, 4):
        pass
    elif image.ndim != 2:
        raise ValueError(
            f"image must be (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, got {_what(image)}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"image is empty: {_what(image)}")
    if image.ndim == 3:
        if image.shape[2] == 3:
            return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if image.shape[2] == 4:
            return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
        image = image[:, :, 0]
    return np.ascontiguousarray(image)


def _check_mask(mask: object, shape: tuple[int, int]) -> np.ndarray | None:
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray):
        raise ValueError(f"mask must be a numpy.ndarray of uint8 or None, got {_what(mask)}")
    if mask.dtype != np.uint8 or mask.ndim != 2 or mask.shape != tuple(shape):
        raise ValueError(
            f"mask must be uint8 of the image's shape {tuple(shape)}, got {_what(mask)}")
    return mask


# ----------------------------------------------------------------------------------
# scratch memory
# ----------------------------------------------------------------------------------

class _Workspace:
    """Named scratch arrays, reused from call to call (re-allocated when a shape or
    dtype changes). Not shared between threads (``Surf`` keeps one per thread)."""

    def __init__(self):
        self.arrays: dict[object, np.ndarray] = {}

    def get(self, name, shape, dtype=np.float32) -> np.ndarray:
        a = self.arrays.get(name)
        shape = tuple(int(v) for v in shape)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = np.empty(shape, dtype)
            self.arrays[name] = a
        return a

    def rows(self, name, n, shape_tail, dtype=np.float32) -> np.ndarray:
        """A C-contiguous (n, *shape_tail) view of a buffer that only grows."""
        a = self.arrays.get(name)
        if a is None or a.shape[0] < n or a.shape[1:] != tuple(shape_tail) or a.dtype != dtype:
            a = np.empty((max(n, 1),) + tuple(shape_tail), dtype)
            self.arrays[name] = a
        return a[:n]


# ----------------------------------------------------------------------------------
# pyramid of block-averaged images (§3.3)
# ----------------------------------------------------------------------------------

class _Pyramid:
    """Level ``o`` is the image averaged over 2**o x 2**o blocks (float32; level 0 is
    the uint8 input). Level pixel ``j`` covers full-resolution pixels
    ``g*j ... g*j + g - 1`` (``g = 2**o``), centre ``g*j + (g - 1)/2``. Every box filter
    of octave ``o`` has sides that are multiples of g (§3.3: filter sizes and sampling
    step double per octave; as in OpenCV the base 9x9 pattern is scaled by ``2**o``),
    so it is an exact box sum on level ``o`` - equivalent to evaluating it on the
    integral image (§3.1) at the octave's sampling step.
    """

    def __init__(self, gray: np.ndarray, ws: _Workspace):
        self.levels: list[np.ndarray] = [gray]
        self.ws = ws

    def level(self, o: int) -> np.ndarray | None:
        while len(self.levels) <= o:
            prev = self.levels[-1]
            h, w = prev.shape[0] // 2, prev.shape[1] // 2
            if h < 1 or w < 1:
                return None
            src = prev[: 2 * h, : 2 * w]
            if src.dtype != np.float32:
                src = src.astype(np.float32)
            dst = self.ws.get(("level", len(self.levels)), (h, w))
            cv2.resize(src, (w, h), dst=dst, interpolation=cv2.INTER_AREA)
            self.levels.append(dst)
        return self.levels[o]

    def max_level(self) -> int:
        h, w = self.levels[0].shape
        return max(0, int(math.floor(math.log2(min(h, w)))))


# ----------------------------------------------------------------------------------
# detector: Fast-Hessian (§3)
# ----------------------------------------------------------------------------------

_BT = cv2.BORDER_REPLICATE


def _lobes(l0: int, gap: bool) -> np.ndarray:
    """1-D lobe kernel: [+1]*l0 [-2]*l0 [+1]*l0, or [-1]*l0 [0] [+1]*l0 (Dxy)."""
    if gap:
        return np.r_[-np.ones(l0), 0.0, np.ones(l0)].astype(np.float32)
    return np.r_[np.ones(l0), -2.0 * np.ones(l0), np.ones(l0)].astype(np.float32)


def _hessian_layer(img: np.ndarray, L: int, dxx: np.ndarray, dyy: np.ndarray,
                   dxy: np.ndarray, ws: _Workspace, padded=None) -> None:
    """Box-filter second derivatives Dxx, Dyy, Dxy for filter side ``L`` (§3.2, fig. 1).

    Parameters
    ----------
    img : ndarray uint8 or float32 (h, w), a pyramid level.
    L : int
        Filter side in level pixels, ``9 + 6k``: lobes ``l0 = L/3`` long and
        ``2*l0 - 1`` wide for Dxx / Dyy (weights +1 -2 +1), four ``l0 x l0`` lobes
        around a one-pixel gap for Dxy (weights +1 / -1).
    dxx, dyy, dxy : ndarray float32 (h, w), filled in.
        Each box sum divided by the box's own area (as OpenCV does, which fixes what
        ``hessian_threshold`` means). Borders replicate.
    ws : scratch buffers.
    padded : (image padded by P on every side with replicated pixels, P) or None.

    The filters are separable. Small ones (L < 27) are one ``cv2.sepFilter2D`` each (a
    1-D lobe kernel and a 1-D box); larger ones are a single running box sum
    (``cv2.boxFilter``, O(1) per pixel like the integral image of §3.1) of one lobe,
    combined at the lobe offsets with shifted views. Both give the paper's box sums;
    the split is by measured speed.
    """
    l0 = L // 3
    wd = 2 * l0 - 1
    a = 1.0 / (l0 * wd)
    if L < 27 or padded is None:
        box = np.full(wd, a, np.float32)
        lob = _lobes(l0, False)
        cv2.sepFilter2D(img, cv2.CV_32F, lob, box, dst=dxx, borderType=_BT)
        cv2.sepFilter2D(img, cv2.CV_32F, box, lob, dst=dyy, borderType=_BT)
        gxy = _lobes(l0, True) * np.float32(1.0 / l0)
        cv2.sepFilter2D(img, cv2.CV_32F, gxy, gxy, dst=dxy, borderType=_BT)
        return
    imp, P = padded
    h, w = img.shape
    b = ws.get(("box", imp.shape), imp.shape)
    # Dxx: lobes of l0 x (2 l0 - 1) centred at x - l0, x, x + l0
    cv2.boxFilter(imp, cv2.CV_32F, (l0, wd), dst=b, normalize=False, borderType=_BT)
    r = b[P:P + h]
    cv2.addWeighted(r[:, P - l0:P - l0 + w], a, r[:, P + l0:P + l0 + w], a, 0.0, dst=dxx)
    cv2.scaleAdd(r[:, P:P + w], -2.0 * a, dxx, dst=dxx)
    # Dyy: the transpose
    cv2.boxFilter(imp, cv2.CV_32F, (wd, l0), dst=b, normalize=False, borderType=_BT)
    r = b[:, P:P + w]
    cv2.addWeighted(r[P - l0:P - l0 + h], a, r[P + l0:P + l0 + h], a, 0.0, dst=dyy)
    cv2.scaleAdd(r[P:P + h], -2.0 * a, dyy, dst=dyy)
    # Dxy: l0 x l0 lobes centred at (+-d, +-d), d = (l0 + 1) / 2 (one-pixel gap)
    cv2.boxFilter(imp, cv2.CV_32F, (l0, l0), dst=b, normalize=False, borderType=_BT)
    d = (l0 + 1) // 2
    lo, hi = slice(P - d, P - d + h), slice(P + d, P + d + h)
    lo_x, hi_x = slice(P - d, P - d + w), slice(P + d, P + d + w)
    cv2.add(b[lo, lo_x], b[hi, hi_x], dst=dxy)
    cv2.subtract(dxy, b[lo, hi_x], dst=dxy)
    cv2.addWeighted(dxy, 1.0 / (l0 * l0), b[hi, lo_x], -1.0 / (l0 * l0), 0.0, dst=dxy)


def _det(dxx: np.ndarray, dyy: np.ndarray, dxy: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``det = Dxx*Dyy - (0.9*Dxy)**2`` (§3.2, eq. (4)) into ``out``; float32. Clobbers
    ``dxy``."""
    cv2.multiply(dxy, dxy, dst=dxy)
    cv2.multiply(dxx, dyy, dst=out)
    cv2.scaleAdd(dxy, -0.81, out, dst=out)
    return out


@dataclass
class _Points:
    """Keypoints as parallel arrays (full-resolution coordinates)."""

    x: np.ndarray  # float64 (N,)
    y: np.ndarray
    size: np.ndarray  # filter side L; scale s = 1.2 * size / 9
    angle: np.ndarray
    response: np.ndarray
    octave: np.ndarray  # int
    class_id: np.ndarray  # int

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, idx) -> _Points:
        return _Points(*(getattr(self, f)[idx] for f in
                         ("x", "y", "size", "angle", "response", "octave", "class_id")))

    @staticmethod
    def concat(parts: list[_Points]) -> _Points:
        if not parts:
            e = np.zeros(0)
            ei = np.zeros(0, np.int64)
            return _Points(e, e, e, e, e, ei, ei)
        return _Points(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                         ("x", "y", "size", "angle", "response", "octave", "class_id")))

    def to_keypoints(self) -> tuple[cv2.KeyPoint, ...]:
        KP = cv2.KeyPoint
        return tuple(KP(x, y, s, a, r, o, c) for x, y, s, a, r, o, c in zip(
            self.x.tolist(), self.y.tolist(), self.size.tolist(), self.angle.tolist(),
            self.response.tolist(), self.octave.tolist(), self.class_id.tolist(), strict=True))

    @staticmethod
    def from_keypoints(kps) -> _Points:
        n = len(kps)
        a = np.empty((n, 5))
        oc = np.empty((n, 2), np.int64)
        for i, kp in enumerate(kps):
            if not isinstance(kp, cv2.KeyPoint):
                raise ValueError(f"keypoints must be cv2.KeyPoint, item {i} is {type(kp).__name__}")
            a[i] = (kp.pt[0], kp.pt[1], kp.size, kp.angle, kp.response)
            oc[i] = (kp.octave, kp.class_id)
        return _Points(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], oc[:, 0], oc[:, 1])


_KERN3 = np.ones((3, 3), np.uint8)


def _detect_octave(img: np.ndarray, o: int, n_octave_layers: int, threshold: float,
                   ws: _Workspace) -> _Points:
    """Find, in one octave, the scale-space maxima of det (§3.4).

    3x3x3 non-maximum suppression (``cv2.dilate`` of the element-wise maximum of three
    neighbouring layers), threshold on det, then the quadratic (Taylor) interpolation of
    position and scale of Brown & Lowe (§3.4): offset = -H^-1 g from finite
    differences; candidates whose offset exceeds ``_MAX_OFFSET`` sample steps in any
    coordinate are dropped. Candidates lie where the next-larger filter fits inside the
    image. The Laplacian sign (§4.3) is read from the same layer's Dxx + Dyy.
    """
    h, w = img.shape
    g = 1 << o
    nl = n_octave_layers + 2
    if min(h, w) <= 2 * ((9 + 6 * 2) // 2 + 1):
        return _Points.concat([])
    dets, traces = [], []
    dxy = ws.get(("dxy", o), (h, w))
    padded = None
    if nl > 3:
        P = 2 * nl + 1  # the largest lobe length l0
        padded = (cv2.copyMakeBorder(img, P, P, P, P, _BT), P)
    for k in range(nl):
        if k > 1 and min(h, w) <= 2 * ((9 + 6 * k) // 2 + 1):
            break  # no candidate layer can use this one
        dxx = ws.get(("dxx", o, k), (h, w))
        dyy = ws.get(("dyy", o, k), (h, w))
        _hessian_layer(img, 9 + 6 * k, dxx, dyy, dxy, ws, padded)
        dets.append(_det(dxx, dyy, dxy, ws.get(("det", o, k), (h, w))))
        traces.append((dxx, dyy))
    thr = float(np.nextafter(np.float32(threshold), np.float32(np.inf)))
    parts = []
    for k in range(1, min(n_octave_layers, len(dets) - 2) + 1):
        margin = (9 + 6 * (k + 1)) // 2 + 1
        if h <= 2 * margin or w <= 2 * margin:
            continue
        r = (slice(margin - 1, h - margin + 1), slice(margin - 1, w - margin + 1))
        shp = (h - 2 * margin + 2, w - 2 * margin + 2)
        m3 = ws.get(("m3", o, k), shp)
        cv2.max(dets[k - 1][r], dets[k][r], dst=m3)
        cv2.max(m3, dets[k + 1][r], dst=m3)
        dil = ws.get(("dil", o, k), shp)
        cv2.dilate(m3, _KERN3, dst=dil)
        cv2.max(dil, thr, dst=dil)
        inner = (slice(margin, h - margin), slice(margin, w - margin))
        ok = ws.get(("ok", o, k), (shp[0] - 2, shp[1] - 2), np.uint8)
        cv2.compare(dets[k][inner], dil[1:-1, 1:-1], cv2.CMP_GE, dst=ok)
        nz = cv2.findNonZero(ok)
        if nz is None:
            continue
        nz = nz.reshape(-1, 2)
        xx = nz[:, 0].astype(np.int64) + margin
        yy = nz[:, 1].astype(np.int64) + margin
        # 27-neighbourhood values, gathered by flat index
        base = yy * w + xx
        v = np.empty((3, 3, 3, yy.size), np.float64)
        for dl in range(3):
            flat = dets[k - 1 + dl].ravel()
            for dy in range(3):
                for dx in range(3):
                    v[dl, dy, dx] = flat[base + ((dy - 1) * w + (dx - 1))]
        c0 = v[1, 1, 1]
        gx = (v[1, 1, 2] - v[1, 1, 0]) * 0.5
        gy = (v[1, 2, 1] - v[1, 0, 1]) * 0.5
        gs = (v[2, 1, 1] - v[0, 1, 1]) * 0.5
        hxx = v[1, 1, 2] + v[1, 1, 0] - 2 * c0
        hyy = v[1, 2, 1] + v[1, 0, 1] - 2 * c0
        hss = v[2, 1, 1] + v[0, 1, 1] - 2 * c0
        hxy = (v[1, 2, 2] - v[1, 2, 0] - v[1, 0, 2] + v[1, 0, 0]) * 0.25
        hxs = (v[2, 1, 2] - v[2, 1, 0] - v[0, 1, 2] + v[0, 1, 0]) * 0.25
        hys = (v[2, 2, 1] - v[2, 0, 1] - v[0, 2, 1] + v[0, 0, 1]) * 0.25
        # solve H d = -g (3x3, symmetric) by the adjugate, vectorised
        c11 = hyy * hss - hys * hys
        c12 = hxs * hys - hxy * hss
        c13 = hxy * hys - hxs * hyy
        c22 = hxx * hss - hxs * hxs
        c23 = hxy * hxs - hxx * hys
        c33 = hxx * hyy - hxy * hxy
        dt = hxx * c11 + hxy * c12 + hxs * c13
        good = np.abs(dt) > 1e-30
        dt = np.where(good, dt, 1.0)
        ox = -(c11 * gx + c12 * gy + c13 * gs) / dt
        oy = -(c12 * gx + c22 * gy + c23 * gs) / dt
        os_ = -(c13 * gx + c23 * gy + c33 * gs) / dt
        good &= (np.abs(ox) <= _MAX_OFFSET) & (np.abs(oy) <= _MAX_OFFSET) & (np.abs(os_) <= _MAX_OFFSET)
        if not good.any():
            continue
        xx, yy, ox, oy, os_, c0 = xx[good], yy[good], ox[good], oy[good], os_[good], c0[good]
        fl = yy * w + xx
        tr = traces[k][0].ravel()[fl] + traces[k][1].ravel()[fl]
        n = xx.size
        parts.append(_Points(
            x=g * (xx + ox) + (g - 1) * 0.5,
            y=g * (yy + oy) + (g - 1) * 0.5,
            size=(9.0 + 6.0 * (k + os_)) * g,
            angle=np.zeros(n),
            response=c0,
            octave=np.full(n, o, np.int64),
            class_id=np.where(tr > 0, 1, -1).astype(np.int64),
        ))
    return _Points.concat(parts)


# ----------------------------------------------------------------------------------
# Haar-wavelet response maps, sampled with cv2.remap (§4)
# ----------------------------------------------------------------------------------

class _HaarMaps:
    """Whole-level Haar wavelet responses dx, dy (§4: "Haar wavelet responses in x and
    y direction"; box sums, §3.1, here as separable ``cv2.sepFilter2D`` passes) for a
    wavelet of side ``h`` level pixels, computed once per call and (level, h) and
    sampled at sub-pixel positions with bilinear ``cv2.remap``. dx = right half - left
    half, dy = lower half - upper half."""

    def __init__(self, pyr: _Pyramid, ws: _Workspace):
        self.pyr = pyr
        self.ws = ws
        self.cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, float]] = {}

    def get(self, o: int, hsz: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Return ``(dx, dy, origin)``: map index ``(i, j)`` lies at level coordinates
        ``(x, y) = (j + origin, i + origin)`` (level pixel centres are integers)."""
        key = (o, hsz)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        img = self.pyr.level(o)
        m = hsz // 2
        if hsz % 2 == 0:
            # even side: centred on pixel corners, taps x-m .. x+m-1 -> origin -0.5
            k1 = np.r_[-np.ones(m), np.ones(m)].astype(np.float32)
            origin = -0.5
        else:
            # odd side: centred on pixels; the central column / row cancels out
            k1 = np.r_[-np.ones(m), 0.0, np.ones(m)].astype(np.float32)
            origin = 0.0
        kb = np.ones(hsz, np.float32)
        anchor = (m, m)
        dx = self.ws.get(("haar-x", o, hsz), img.shape)
        dy = self.ws.get(("haar-y", o, hsz), img.shape)
        cv2.sepFilter2D(img, cv2.CV_32F, k1, kb, dst=dx, anchor=anchor, borderType=_BT)
        cv2.sepFilter2D(img, cv2.CV_32F, kb, k1, dst=dy, anchor=anchor, borderType=_BT)
        out = (dx, dy, origin)
        self.cache[key] = out
        return out


def _buckets(r: np.ndarray, max_level: int) -> tuple[np.ndarray, np.ndarray]:
    """Pyramid level and whole-pixel wavelet side for wavelets of side ``r`` (full-res)."""
    with np.errstate(divide="ignore"):
        o = np.floor(np.log2(np.maximum(r, 1e-6) / _MAP_LO))
    o = np.clip(o, 0, max_level).astype(np.int64)
    hsz = np.maximum(np.rint(r / (2.0 ** o)), 2).astype(np.int64)
    return o, hsz


def _grouped(keys: np.ndarray):
    """Yield (key, index) per distinct key; index is a slice when the group is one
    contiguous run (always so for sorted keys), else an index array."""
    n = keys.size
    if n == 0:
        return
    if keys[0] == keys[-1] and (n < 3 or np.all(keys == keys[0])):
        yield int(keys[0]), slice(0, n)
        return
    d = np.diff(keys)
    if np.all(d >= 0):
        cuts = [0, *(np.flatnonzero(d) + 1).tolist(), n]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            yield int(keys[a]), slice(a, b)
        return
    for u in np.unique(keys).tolist():
        yield u, np.flatnonzero(keys == u)


def _sample(maps: _HaarMaps, o_arr, h_arr, kx, ky, s, offx, offy, rot=None, out=None,
            tag=""):
    """Sample the Haar responses dx, dy for N keypoints at M offsets each.

    Parameters
    ----------
    maps : _HaarMaps
    o_arr, h_arr : ndarray int (N,)
        Pyramid level and wavelet side (level pixels) per keypoint (``_buckets``).
    kx, ky, s : ndarray (N,)
        Keypoint centres (full resolution) and scales.
    offx, offy : ndarray float32 (M,)
        Sample offsets in units of s, in the keypoint frame.
    rot : (cos, sin) ndarrays (N,) or None
        Rotation of the sample grid (§4.2: the square region is oriented along the
        dominant orientation).
    out : (dx, dy) float32 (N, M) arrays to fill, or None.
    tag : str, names the scratch buffers.

    Returns
    -------
    dx, dy : ndarray float32 (N, M), Haar responses along the image axes; zero where a
    sample falls outside the image.

    One bilinear ``cv2.remap`` per (level, wavelet side) bucket and component.
    """
    n, mm = kx.shape[0], offx.shape[0]
    ws = maps.ws
    if out is None:
        out = (ws.rows(tag + "dx", n, (mm,)), ws.rows(tag + "dy", n, (mm,)))
    dxo, dyo = out
    key = o_arr * 4096 + h_arr
    q = np.stack([np.ones(mm, np.float32), offx, offy]).astype(np.float32)  # (3, M)
    for kk, idx in _grouped(key):
        o, hsz = divmod(int(kk), 4096)
        dxm, dym, origin = maps.get(o, hsz)
        g = float(1 << o)
        nb = (idx.stop - idx.start) if isinstance(idx, slice) else idx.size
        px = np.empty((nb, 3), np.float32)
        py = np.empty((nb, 3), np.float32)
        sg = s[idx] / g
        px[:, 0] = (kx[idx] - (g - 1) * 0.5) / g - origin
        py[:, 0] = (ky[idx] - (g - 1) * 0.5) / g - origin
        if rot is None:
            px[:, 1], px[:, 2] = sg, 0.0
            py[:, 1], py[:, 2] = 0.0, sg
        else:
            c, sn = rot[0][idx] * sg, rot[1][idx] * sg
            px[:, 1], px[:, 2] = c, -sn
            py[:, 1], py[:, 2] = sn, c
        mx = np.matmul(px, q, out=ws.rows(tag + "mx", nb, (mm,)))
        my = np.matmul(py, q, out=ws.rows(tag + "my", nb, (mm,)))
        for a in range(0, nb, 30000):  # remap's map size limit is SHRT_MAX
            sl = slice(a, min(nb, a + 30000))
            if isinstance(idx, slice):
                rows = slice(idx.start + sl.start, idx.start + sl.stop)
                cv2.remap(dxm, mx[sl], my[sl], _INTERP, dst=dxo[rows],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                cv2.remap(dym, mx[sl], my[sl], _INTERP, dst=dyo[rows],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            else:
                dxo[idx[sl]] = cv2.remap(dxm, mx[sl], my[sl], _INTERP,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                dyo[idx[sl]] = cv2.remap(dym, mx[sl], my[sl], _INTERP,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return dxo, dyo


# orientation sample grid (§4.1): integer steps of s within radius 6s, Gaussian sigma 2s
_OI, _OJ = np.meshgrid(np.arange(-6, 7), np.arange(-6, 7))
_OSEL = (_OI ** 2 + _OJ ** 2) <= 36
_ORI_X = _OI[_OSEL].astype(np.float32)
_ORI_Y = _OJ[_OSEL].astype(np.float32)
_ORI_W = np.exp(-(_ORI_X ** 2 + _ORI_Y ** 2) / (2 * 2.0 ** 2)).astype(np.float32)

# descriptor sample grid (§4.2): 20s window, 4x4 sub-regions of 5x5 samples spaced s,
# Gaussian sigma 3.3s centred on the keypoint; row-major (y, then x) in the keypoint frame
_DI = (np.arange(20, dtype=np.float32) - 9.5)
_DESC_Y, _DESC_X = (a.ravel() for a in np.meshgrid(_DI, _DI, indexing="ij"))
_DESC_G = np.exp(-(_DESC_X ** 2 + _DESC_Y ** 2) / (2 * 3.3 ** 2)).astype(np.float32)
_SUB = ((np.arange(400) // 20) // 5) * 4 + (np.arange(400) % 20) // 5
_DESC_W = np.zeros((400, 16), np.float32)
_DESC_W[np.arange(400), _SUB] = _DESC_G


def _orientation(maps: _HaarMaps, o: np.ndarray, hsz: np.ndarray, x: np.ndarray,
                 y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Dominant orientation (§4.1), degrees in [0, 360), image axes (y down).

    Haar responses of side 4s (``o, hsz`` from ``_buckets(4s)``) at the 113 sample points
    (spacing s) within radius 6s, weighted by a Gaussian (sigma = 2s) centred on the
    keypoint; the response vectors are summed inside a sliding angular window of pi/3,
    moved in steps of 360/_ORI_BINS degrees (a weighted angle histogram and a circular
    running sum, for all keypoints at once); the longest sum gives the orientation.
    Inputs are arrays (N,); returns float64 (N,).
    """
    n = x.shape[0]
    if n == 0:
        return np.zeros(0)
    ws = maps.ws
    dx, dy = _sample(maps, o, hsz, x, y, s, _ORI_X, _ORI_Y, tag="ori-")
    dx *= _ORI_W
    dy *= _ORI_W
    ang = cv2.phase(dx, dy, angleInDegrees=True, angle=ws.rows("ori-ang", n, dx.shape[1:]))
    ang *= np.float32(_ORI_BINS / 360.0)
    b = ws.rows("ori-bin", n, dx.shape[1:], np.int32)
    np.copyto(b, ang, casting="unsafe")
    b[b >= _ORI_BINS] = 0
    b += (np.arange(n, dtype=np.int32) * _ORI_BINS)[:, None]
    bf = b.ravel()
    hist = np.bincount(bf, dx.ravel(), n * _ORI_BINS) + 1j * np.bincount(bf, dy.ravel(), n * _ORI_BINS)
    hist = hist.reshape(n, _ORI_BINS)
    W = _ORI_WINDOW
    c = np.empty((n, _ORI_BINS + W), np.complex128)
    c[:, 0] = 0
    np.cumsum(hist, axis=1, out=c[:, 1:_ORI_BINS + 1])
    c[:, _ORI_BINS + 1:] = c[:, _ORI_BINS:_ORI_BINS + 1] + c[:, 1:W]
    win = c[:, W:] - c[:, :_ORI_BINS]  # window starting at bin j: bins j .. j+W-1
    best = np.argmax(win.real ** 2 + win.imag ** 2, axis=1)
    v = win[np.arange(n), best]
    a = np.degrees(np.arctan2(v.imag, v.real))
    a = np.where(a < 0, a + 360.0, a)
    return np.where(a >= 360.0, 0.0, a)


def _descriptors(maps: _HaarMaps, o: np.ndarray, hsz: np.ndarray, x: np.ndarray,
                 y: np.ndarray, s: np.ndarray, angle: np.ndarray, extended: bool,
                 out: np.ndarray) -> None:
    """SURF descriptor (§4.2) of N keypoints into ``out``, float32 (N, 64) or (N, 128),
    rows L2-normalised.

    The 20s window, rotated to the keypoint's angle, holds 4x4 sub-regions of 5x5
    samples; Haar responses of side 2s (``o, hsz`` from ``_buckets(2s)``) are sampled
    with one ``cv2.remap`` per (pyramid level, wavelet side) bucket, rotated into the
    keypoint frame (u along the orientation, v across it), Gaussian-weighted
    (sigma = 3.3s) and summed per sub-region by one matrix product with a (400, 16)
    weight matrix. Per sub-region: (sum u, sum v, sum |u|, sum |v|). Extended (§4.2,
    SURF-128): (sum u | v<0, sum u | v>=0, sum |u| | v<0, sum |u| | v>=0, sum v | u<0,
    sum v | u>=0, sum |v| | u<0, sum |v| | u>=0).
    """
    n = x.shape[0]
    if n == 0:
        return
    th = np.radians(angle)
    c, sn = np.cos(th), np.sin(th)
    c32 = c.astype(np.float32)[:, None]
    s32 = sn.astype(np.float32)[:, None]
    if not extended:
        ws = maps.ws
        buf = ws.rows("desc-buf", 4 * n, (400,)).reshape(4, n, 400)
        dx, dy = _sample(maps, o, hsz, x, y, s, _DESC_X, _DESC_Y, rot=(c, sn),
                         out=(buf[0], buf[1]), tag="desc-")
        u, v = buf[2], buf[3]
        tmp = ws.rows("desc-tmp", n, (400,))
        np.multiply(dx, c32, out=u)
        np.multiply(dy, s32, out=tmp)
        u += tmp
        np.multiply(dy, c32, out=v)
        np.multiply(dx, s32, out=tmp)
        v -= tmp
        np.abs(u, out=u)
        np.abs(v, out=v)
        sums = np.matmul(buf.reshape(4 * n, 400), _DESC_W,
                         out=ws.rows("desc-sums", 4 * n, (16,))).reshape(4, n, 16)
        d = out.reshape(n, 16, 4)
        # linear sums rotate like the responses: sum u = c sum dx + s sum dy
        d[:, :, 0] = sums[0] * c32 + sums[1] * s32
        d[:, :, 1] = sums[1] * c32 - sums[0] * s32
        d[:, :, 2] = sums[2]
        d[:, :, 3] = sums[3]
    else:
        dx, dy = _sample(maps, o, hsz, x, y, s, _DESC_X, _DESC_Y, rot=(c, sn))
        u = dx * c32 + dy * s32
        v = dy * c32 - dx * s32
        vneg = v < 0
        uneg = u < 0
        au, av = np.abs(u), np.abs(v)
        zero = np.float32(0)
        buf = np.empty((8, n, 400), np.float32)
        np.copyto(buf[0], np.where(vneg, u, zero))
        np.subtract(u, buf[0], out=buf[1])
        np.copyto(buf[2], np.where(vneg, au, zero))
        np.subtract(au, buf[2], out=buf[3])
        np.copyto(buf[4], np.where(uneg, v, zero))
        np.subtract(v, buf[4], out=buf[5])
        np.copyto(buf[6], np.where(uneg, av, zero))
        np.subtract(av, buf[6], out=buf[7])
        sums = buf.reshape(8 * n, 400) @ _DESC_W
        out.reshape(n, 16, 8)[:] = sums.reshape(8, n, 16).transpose(1, 2, 0)
    norm = np.sqrt(np.einsum("ij,ij->i", out, out))
    norm[norm == 0] = 1.0
    out /= norm[:, None].astype(np.float32)


# keypoints per block in the description pass: keeps the block's working set (about
# 1.5 MB) in the L2 cache, which makes the element-wise passes several times faster
_BLOCK = 256


def _describe(maps: _HaarMaps, max_level: int, pts: _Points, upright: bool,
              extended: bool, orient_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Orientation (§4.1, unless ``upright``) and descriptors (§4.2) of keypoints sorted
    by descriptor bucket; processed in blocks of ``_BLOCK`` keypoints.

    Returns ``(angle float64 (N,), descriptors float32 (N, 64|128))``.
    """
    n = len(pts)
    dim = 128 if extended else 64
    desc = np.zeros((0 if orient_only else n, dim), np.float32)
    angle = np.zeros(n)
    s = pts.size * (1.2 / 9.0)
    od, hd = _buckets(2.0 * s, max_level)
    oo, ho = _buckets(4.0 * s, max_level)
    for a in range(0, n, _BLOCK):
        b = slice(a, min(n, a + _BLOCK))
        if not upright:
            angle[b] = _orientation(maps, oo[b], ho[b], pts.x[b], pts.y[b], s[b])
        if not orient_only:
            _descriptors(maps, od[b], hd[b], pts.x[b], pts.y[b], s[b], angle[b], extended, desc[b])
    return angle, desc


# ----------------------------------------------------------------------------------
# public class
# ----------------------------------------------------------------------------------

class Surf:
    """SURF detector and descriptor with the interface of OpenCV's ``cv2.Feature2D``.

    Parameters
    ----------
    hessian_threshold : float, default 100.0
        Keep maxima with ``det(H) > hessian_threshold`` (det on 0-255 intensities,
        area-normalised responses, as OpenCV). Finite, >= 0.
    n_octaves : int, default 4
        Number of octaves (>= 1).
    n_octave_layers : int, default 3
        Layers per octave in which maxima are sought (>= 1); ``n_octave_layers + 2``
        filters are evaluated per octave.
    extended : bool, default False
        128-element descriptors instead of 64.
    upright : bool, default False
        U-SURF: no orientation assignment; every keypoint gets ``angle = 0.0``.

    Raises
    ------
    ValueError
        On a negative or non-finite threshold or counts < 1.
    """

    def __init__(self, hessian_threshold: float = 100.0, n_octaves: int = 4,
                 n_octave_layers: int = 3, extended: bool = False, upright: bool = False):
        self.setHessianThreshold(hessian_threshold)
        self.setNOctaves(n_octaves)
        self.setNOctaveLayers(n_octave_layers)
        self.setExtended(extended)
        self.setUpright(upright)
        self.last_timing: dict[str, float] = {}
        self._local = threading.local()

    def _workspace(self) -> _Workspace:
        ws = getattr(self._local, "ws", None)
        if ws is None:
            ws = self._local.ws = _Workspace()
        return ws

    def release_buffers(self) -> None:
        """Free the scratch arrays this thread keeps between calls (about 20 float32
        images' worth for the largest image seen)."""
        self._local.ws = None

    # ----- parameters --------------------------------------------------------------
    def getHessianThreshold(self) -> float:
        return self._threshold

    def setHessianThreshold(self, value: float) -> None:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"hessian_threshold must be a finite number >= 0, got {value!r}") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"hessian_threshold must be a finite number >= 0, got {value!r}")
        self._threshold = v

    @staticmethod
    def _count(name: str, value) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        return int(value)

    def getNOctaves(self) -> int:
        return self._n_octaves

    def setNOctaves(self, value: int) -> None:
        self._n_octaves = self._count("n_octaves", value)

    def getNOctaveLayers(self) -> int:
        return self._n_layers

    def setNOctaveLayers(self, value: int) -> None:
        self._n_layers = self._count("n_octave_layers", value)

    def getExtended(self) -> bool:
        return self._extended

    def setExtended(self, value: bool) -> None:
        self._extended = bool(value)

    def getUpright(self) -> bool:
        return self._upright

    def setUpright(self, value: bool) -> None:
        self._upright = bool(value)

    def descriptorSize(self) -> int:
        """64, or 128 when extended."""
        return 128 if self._extended else 64

    def descriptorType(self) -> int:
        """``cv2.CV_32F``."""
        return cv2.CV_32F

    def defaultNorm(self) -> int:
        """``cv2.NORM_L2``."""
        return cv2.NORM_L2

    def getDefaultName(self) -> str:
        return "Feature2D.SURF"

    def __repr__(self) -> str:
        return (f"Surf(hessian_threshold={self._threshold!r}, n_octaves={self._n_octaves}, "
                f"n_octave_layers={self._n_layers}, extended={self._extended}, "
                f"upright={self._upright})")

    # ----- internals ---------------------------------------------------------------
    def _detect_points(self, pyr: _Pyramid, mask: np.ndarray | None) -> _Points:
        parts = []
        for o in range(self._n_octaves):
            lev = pyr.level(o)
            if lev is None:
                break
            parts.append(_detect_octave(lev, o, self._n_layers, self._threshold, pyr.ws))
        pts = _Points.concat(parts)
        if mask is not None and len(pts):
            h, w = mask.shape
            xi = np.clip(np.rint(pts.x).astype(np.int64), 0, w - 1)
            yi = np.clip(np.rint(pts.y).astype(np.int64), 0, h - 1)
            pts = pts.take(mask[yi, xi] != 0)
        return pts

    def _describe_points(self, pyr: _Pyramid, pts: _Points) -> tuple[_Points, np.ndarray]:
        n = len(pts)
        if n == 0:
            return pts, np.zeros((0, self.descriptorSize()), np.float32)
        max_level = pyr.max_level()
        maps = _HaarMaps(pyr, pyr.ws)
        # sort by descriptor bucket so that each bucket is one contiguous block
        o, hsz = _buckets(2.4 / 9.0 * pts.size, max_level)
        order = np.argsort(o * 4096 + hsz, kind="stable")
        sp = pts.take(order)
        sp.angle, desc = _describe(maps, max_level, sp, self._upright, self._extended)
        inv = np.empty_like(order)
        inv[order] = np.arange(n)
        return sp.take(inv), desc[inv]

    # ----- cv2.Feature2D interface ---------------------------------------------------
    def detect(self, image: np.ndarray, mask: np.ndarray | None = None) -> tuple[cv2.KeyPoint, ...]:
        """Detect keypoints (Fast-Hessian, §3) and, unless ``upright``, assign their
        orientation (§4.1).

        Parameters
        ----------
        image : ndarray uint8, (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA
        mask : ndarray uint8 (H, W) or None; keypoints whose rounded centre falls on a
            zero are dropped.

        Returns
        -------
        tuple of cv2.KeyPoint
            In octave, layer, row-major order. Same keypoints (and angles) as
            ``detectAndCompute``.

        Raises
        ------
        ValueError
            If the image or mask is not as described.
        """
        gray = _as_gray(image)
        mask = _check_mask(mask, gray.shape)
        pyr = _Pyramid(gray, self._workspace())
        pts = self._detect_points(pyr, mask)
        if not self._upright and len(pts):
            max_level = pyr.max_level()
            o, hsz = _buckets(2.4 / 9.0 * pts.size, max_level)
            order = np.argsort(o * 4096 + hsz, kind="stable")
            ang, _ = _describe(_HaarMaps(pyr, pyr.ws), max_level, pts.take(order), False, False, True)
            pts.angle[order] = ang
        return pts.to_keypoints()

    def compute(self, image: np.ndarray, keypoints) -> tuple[tuple[cv2.KeyPoint, ...], np.ndarray]:
        """Describe given keypoints (§4).

        Orientation is (re)assigned (§4.1) unless ``upright``; keypoints whose centre
        is not on the image (or not finite) or whose size is not > 0 are dropped, as
        OpenCV drops keypoints it cannot describe.

        Returns
        -------
        keypoints : tuple of cv2.KeyPoint, in the given order
        descriptors : ndarray float32 (N, 64) or (N, 128)
        """
        gray = _as_gray(image)
        return self._compute(_Pyramid(gray, self._workspace()), keypoints)

    def _compute(self, pyr: _Pyramid, keypoints):
        if keypoints is None:
            keypoints = ()
        pts = _Points.from_keypoints(list(keypoints))
        h, w = pyr.levels[0].shape
        with np.errstate(invalid="ignore"):
            ok = (np.isfinite(pts.size) & (pts.size > 0) & (pts.x >= -0.5) & (pts.x < w - 0.5)
                  & (pts.y >= -0.5) & (pts.y < h - 0.5))
        if not ok.all():
            pts = pts.take(ok)
        pts, desc = self._describe_points(pyr, pts)
        return pts.to_keypoints(), desc

    def detectAndCompute(self, image: np.ndarray, mask: np.ndarray | None = None,
                         useProvidedKeypoints: bool = False, keypoints=None):
        """Detect keypoints and compute their descriptors in one pass.

        Parameters
        ----------
        image : ndarray uint8, (H, W), (H, W, 3) BGR or (H, W, 4) BGRA
        mask : ndarray uint8 (H, W) or None
        useProvidedKeypoints : bool
            If true, describe ``keypoints`` instead of detecting (as ``compute``).
        keypoints : sequence of cv2.KeyPoint, used only with ``useProvidedKeypoints``.

        Returns
        -------
        keypoints : tuple of cv2.KeyPoint
        descriptors : ndarray float32 (N, 64) or (N, 128)

        Timings of the last call (seconds) are left in ``self.last_timing``
        (``detect``, ``describe``).
        """
        gray = _as_gray(image)
        mask = _check_mask(mask, gray.shape)
        t0 = time.perf_counter()
        pyr = _Pyramid(gray, self._workspace())
        if useProvidedKeypoints:
            return self._compute(pyr, keypoints)
        pts = self._detect_points(pyr, mask)
        t1 = time.perf_counter()
        pts, desc = self._describe_points(pyr, pts)
        kps = pts.to_keypoints()
        t2 = time.perf_counter()
        self.last_timing = {"detect": t1 - t0, "describe": t2 - t1}
        return kps, desc
