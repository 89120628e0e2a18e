"""Orientation assignment and descriptor (CVIU 2008 §4), sampled from whole-level
Haar response maps with cv2.remap for all keypoints at once."""

from __future__ import annotations

import cv2
import numpy as np

from ._common import _BT, _Points, _Pyramid, _Workspace

# Sliding orientation window (§4.1): pi/3 wide, moved in steps of 360/_ORI_BINS degrees.
_ORI_BINS = 72
_ORI_WINDOW = _ORI_BINS // 6
# column j sums the window of bins j .. j + _ORI_WINDOW - 1 (mod _ORI_BINS)
_ORI_WINDOWS = (((np.arange(_ORI_BINS)[:, None] - np.arange(_ORI_BINS)[None, :])
                 % _ORI_BINS) < _ORI_WINDOW).astype(np.float64)
# Haar-response maps for a wavelet of side r (full-resolution pixels) are sampled from
# pyramid level o with r / 2**o in [_MAP_LO, 2*_MAP_LO): the map's grid is then at least
# _MAP_LO times finer than the wavelet, and the wavelet side is rounded to whole level
# pixels (relative error <= 1 / (2*_MAP_LO)).
_MAP_LO = 3.0
# Interpolation of the response maps at the (rotated, sub-pixel) sample points of the
# descriptor, and at the (axis-aligned) sample points of the orientation vote.
_INTERP = cv2.INTER_LINEAR
_ORI_INTERP = cv2.INTER_LINEAR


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
        k1, kb, origin = _haar_kernels(hsz)
        m = hsz // 2
        anchor = (m, m)
        dx = self.ws.get(("haar-x", o, hsz), img.shape)
        dy = self.ws.get(("haar-y", o, hsz), img.shape)
        cv2.sepFilter2D(img, cv2.CV_32F, k1, kb, dst=dx, anchor=anchor, borderType=_BT)
        cv2.sepFilter2D(img, cv2.CV_32F, kb, k1, dst=dy, anchor=anchor, borderType=_BT)
        out = (dx, dy, origin)
        self.cache[key] = out
        return out


_KERNELS: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}


def _haar_kernels(hsz: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The 1-D kernels of a Haar wavelet of side ``hsz`` (difference, box) and the map
    origin they give (:meth:`_HaarMaps.get`); cached."""
    k = _KERNELS.get(hsz)
    if k is None:
        m = hsz // 2
        if hsz % 2 == 0:
            # even side: centred on pixel corners, taps x-m .. x+m-1 -> origin -0.5
            k1 = np.r_[-np.ones(m), np.ones(m)].astype(np.float32)
        else:
            # odd side: centred on pixels; the central column / row cancels out
            k1 = np.r_[-np.ones(m), 0.0, np.ones(m)].astype(np.float32)
        k = _KERNELS[hsz] = (k1, np.ones(hsz, np.float32), float(_origin(hsz)))
    return k


def _origin(hsz) -> np.ndarray:
    """Level coordinate of a response map's index 0, per wavelet side (int or array):
    -0.5 for even sides (centred on pixel corners), 0 for odd ones (centred on pixels)."""
    return np.where(np.asarray(hsz) % 2 == 0, -0.5, 0.0)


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
    change = np.flatnonzero(keys[1:] != keys[:-1])
    if change.size == 0:
        yield int(keys[0]), slice(0, n)
        return
    if bool((keys[1:] >= keys[:-1]).all()):
        cuts = [0, *(change + 1).tolist(), n]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            yield int(keys[a]), slice(a, b)
        return
    for u in np.unique(keys).tolist():
        yield u, np.flatnonzero(keys == u)


def _sample(maps: _HaarMaps, o_arr, h_arr, kx, ky, s, q, rot=None, out=None,
            tag="", interp=None):
    """Sample the Haar responses dx, dy for N keypoints at M offsets each.

    Parameters
    ----------
    maps : _HaarMaps
    o_arr, h_arr : ndarray int (N,)
        Pyramid level and wavelet side (level pixels) per keypoint (``_buckets``).
    kx, ky, s : ndarray (N,)
        Keypoint centres (full resolution) and scales.
    q : ndarray float32 (3, M)
        ``[1; offx; offy]``: sample offsets in units of s, in the keypoint frame
        (``_ORI_Q``, ``_DESC_Q``).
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
    n, mm = kx.shape[0], q.shape[1]
    ws = maps.ws
    interp = _INTERP if interp is None else interp
    if out is None:
        out = (ws.rows(tag + "dx", n, (mm,)), ws.rows(tag + "dy", n, (mm,)))
    dxo, dyo = out
    if n == 0:
        return dxo, dyo
    # sample coordinates in each keypoint's map, for the whole block at once: level
    # coordinates (pixel centres at integers) minus the map's origin
    inv = np.ldexp(1.0, -o_arr)  # 1 / 2**o
    sg = s * inv
    px = ws.rows(tag + "px", n, (3,))
    py = ws.rows(tag + "py", n, (3,))
    org = _origin(h_arr)
    px[:, 0] = (kx + 0.5) * inv - 0.5 - org  # (x - (g - 1) / 2) / g
    py[:, 0] = (ky + 0.5) * inv - 0.5 - org
    if rot is None:
        px[:, 1], px[:, 2] = sg, 0.0
        py[:, 1], py[:, 2] = 0.0, sg
    else:
        c, sn = rot[0] * sg, rot[1] * sg
        px[:, 1], px[:, 2] = c, -sn
        py[:, 1], py[:, 2] = sn, c
    mx = np.matmul(px, q, out=ws.rows(tag + "mx", n, (mm,)))
    my = np.matmul(py, q, out=ws.rows(tag + "my", n, (mm,)))
    key = o_arr * 4096 + h_arr
    for kk, idx in _grouped(key):
        o, hsz = divmod(int(kk), 4096)
        dxm, dym, _ = maps.get(o, hsz)
        if isinstance(idx, slice):
            for a in range(idx.start, idx.stop, 30000):  # remap's map size limit: SHRT_MAX
                r = slice(a, min(idx.stop, a + 30000))
                cv2.remap(dxm, mx[r], my[r], interp, dst=dxo[r],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                cv2.remap(dym, mx[r], my[r], interp, dst=dyo[r],
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        else:
            for a in range(0, idx.size, 30000):
                r = idx[a:a + 30000]
                dxo[r] = cv2.remap(dxm, mx[r], my[r], interp,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                dyo[r] = cv2.remap(dym, mx[r], my[r], interp,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return dxo, dyo


# orientation sample grid (§4.1): integer steps of s within radius 6s, Gaussian sigma 2s
_OI, _OJ = np.meshgrid(np.arange(-6, 7), np.arange(-6, 7))
_OSEL = (_OI ** 2 + _OJ ** 2) <= 36
_ORI_X = _OI[_OSEL].astype(np.float32)
_ORI_Y = _OJ[_OSEL].astype(np.float32)
_ORI_W = np.exp(-(_ORI_X ** 2 + _ORI_Y ** 2) / (2 * 2.0 ** 2))  # float64: bincount weights
_ORI_Q = np.stack([np.ones_like(_ORI_X), _ORI_X, _ORI_Y]).astype(np.float32)

# descriptor sample grid (§4.2): 20s window, 4x4 sub-regions of 5x5 samples spaced s,
# Gaussian sigma 3.3s centred on the keypoint; row-major (y, then x) in the keypoint frame
_DI = (np.arange(20, dtype=np.float32) - 9.5)
_DESC_Y, _DESC_X = (a.ravel() for a in np.meshgrid(_DI, _DI, indexing="ij"))
_DESC_Q = np.stack([np.ones_like(_DESC_X), _DESC_X, _DESC_Y]).astype(np.float32)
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
    m = _ORI_Q.shape[1]
    dx, dy = _sample(maps, o, hsz, x, y, s, _ORI_Q, tag="ori-", interp=_ORI_INTERP)
    # angle bin of every response (the Gaussian weight does not change the angle)
    ang = cv2.phase(dx, dy, angleInDegrees=True, angle=ws.rows("ori-ang", n, (m,)))
    ang *= np.float32(_ORI_BINS / 360.0)
    b = ws.rows("ori-bin", n, (m,), np.intp)
    np.copyto(b, ang, casting="unsafe")
    b[b >= _ORI_BINS] = 0  # phase() may return exactly 360
    b += (np.arange(n, dtype=np.intp) * _ORI_BINS)[:, None]
    bf = b.ravel()
    # weighted histograms (float64 and intp as np.bincount wants them: no conversions)
    wx = np.multiply(dx, _ORI_W, out=ws.rows("ori-wx", n, (m,), np.float64))
    wy = np.multiply(dy, _ORI_W, out=ws.rows("ori-wy", n, (m,), np.float64))
    hist = ws.rows("ori-hist", 2 * n, (_ORI_BINS,), np.float64)
    hist[:n] = np.bincount(bf, wx.ravel(), n * _ORI_BINS).reshape(n, _ORI_BINS)
    hist[n:] = np.bincount(bf, wy.ravel(), n * _ORI_BINS).reshape(n, _ORI_BINS)
    # the sliding window's sums, one matrix product: win[:, j] = bins j .. j+W-1 (mod)
    win = np.matmul(hist, _ORI_WINDOWS, out=ws.rows("ori-win", 2 * n, (_ORI_BINS,), np.float64))
    win_x, win_y = win[:n], win[n:]
    best = np.argmax(win_x * win_x + win_y * win_y, axis=1)
    rows = np.arange(n)
    best_x, best_y = win_x[rows, best], win_y[rows, best]
    a = np.degrees(np.arctan2(best_y, best_x))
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
        dx, dy = _sample(maps, o, hsz, x, y, s, _DESC_Q, rot=(c, sn),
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
        dx, dy = _sample(maps, o, hsz, x, y, s, _DESC_Q, rot=(c, sn))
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
    for b in (slice(a, min(n, a + _BLOCK)) for a in range(0, n, _BLOCK)):
        if not upright:
            angle[b] = _orientation(maps, oo[b], ho[b], pts.x[b], pts.y[b], s[b])
        if not orient_only:
            _descriptors(maps, od[b], hd[b], pts.x[b], pts.y[b], s[b], angle[b], extended, desc[b])
    return angle, desc
