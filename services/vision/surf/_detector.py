"""Fast-Hessian detector (CVIU 2008 §3): box-filter Hessian, scale space,
non-maximum suppression and interpolation."""

from __future__ import annotations

import cv2
import numpy as np

from ._common import _BT, _Points, _Workspace

# Interpolated extrema whose offset exceeds this (in sample units, any of x, y, scale)
# are rejected (§3.4, after Brown & Lowe 2002).
_MAX_OFFSET = 1.0
# The relative weight of Dxy in det (§3.2, eq. (4)): sqrt(0.81).
_W_DXY = 0.9


# ----------------------------------------------------------------------------------
# detector: Fast-Hessian (§3)
# ----------------------------------------------------------------------------------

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
        ``hessian_threshold`` means). Borders replicate. ``dxy`` carries the 0.9
        weight of eq. (4) already (``0.9 * Dxy``).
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
        cv2.sepFilter2D(img, cv2.CV_32F, gxy, gxy * np.float32(_W_DXY), dst=dxy, borderType=_BT)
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
    cv2.addWeighted(dxy, _W_DXY / (l0 * l0), b[hi, lo_x], -_W_DXY / (l0 * l0), 0.0, dst=dxy)


def _det(dxx: np.ndarray, dyy: np.ndarray, wdxy: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``det = Dxx*Dyy - (0.9*Dxy)**2`` (§3.2, eq. (4)) into ``out``, float32, in two
    passes; ``wdxy`` is ``0.9 * Dxy`` (``_hessian_layer`` applies the weight)."""
    cv2.multiply(wdxy, wdxy, dst=out, scale=-1.0)
    cv2.accumulateProduct(dxx, dyy, out)
    return out


_KERN3 = np.ones((3, 3), np.uint8)


def _detect_octave(img: np.ndarray, o: int, n_octave_layers: int, threshold: float,
                   ws: _Workspace) -> list:
    """Find, in one octave, the scale-space maxima of det (§3.4) above the threshold.

    3x3x3 non-maximum suppression: ``cv2.dilate`` of the element-wise maximum of three
    neighbouring layers, compared with the middle one. Candidates lie where the
    next-larger filter fits inside the image. Returns, per candidate layer, the det
    values of the 27-neighbourhood (float64 (3, 9, n)), the level positions, the layer
    index and the Laplacian Dxx + Dyy (§4.3), for ``_interpolate``.
    """
    h, w = img.shape
    nl = n_octave_layers + 2
    if min(h, w) <= 2 * ((9 + 6 * 2) // 2 + 1):
        return []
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
        # 27-neighbourhood values, gathered by flat index (3 gathers of (9, n))
        base = yy * w + xx
        offs = (np.arange(3)[:, None] - 1) * w + (np.arange(3)[None, :] - 1)
        idx = base[None, :] + offs.reshape(9, 1)
        v = np.empty((3, 9, yy.size), np.float64)
        for dl in range(3):
            v[dl] = dets[k - 1 + dl].ravel()[idx]
        tr = traces[k][0].ravel()[base] + traces[k][1].ravel()[base]
        parts.append((v, xx, yy, np.full(xx.size, k, np.int64), tr))
    return parts


def _interpolate(cands: list[tuple[int, list]]) -> _Points:
    """Quadratic (Taylor) interpolation of the maxima in x, y and scale (§3.4, after
    Brown & Lowe 2002): offset = -H^-1 g from finite differences of det over the
    3x3x3 neighbourhood, all candidates of all octaves at once; candidates whose
    offset exceeds ``_MAX_OFFSET`` sample steps in any coordinate, or whose H is
    singular, are dropped."""
    parts = [(o, c) for o, cl in cands for c in cl]
    if not parts:
        return _Points.concat([])
    v = np.concatenate([c[0] for _, c in parts], axis=2).reshape(3, 3, 3, -1)
    xx = np.concatenate([c[1] for _, c in parts])
    yy = np.concatenate([c[2] for _, c in parts])
    kk = np.concatenate([c[3] for _, c in parts])
    tr = np.concatenate([c[4] for _, c in parts])
    oo = np.concatenate([np.full(c[1].size, o, np.int64) for o, c in parts])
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
    g = (1 << oo).astype(np.float64)
    pts = _Points(
        x=g * (xx + ox) + (g - 1) * 0.5,
        y=g * (yy + oy) + (g - 1) * 0.5,
        size=(9.0 + 6.0 * (kk + os_)) * g,
        angle=np.zeros(xx.size),
        response=c0,
        octave=oo,
        class_id=np.where(tr > 0, 1, -1).astype(np.int64),
    )
    return pts.take(good)
