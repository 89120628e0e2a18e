"""Hue–saturation histogram models and their back projection (the paper's section III-B).

A model's colour is a 16 x 16 histogram over hue (OpenCV's 0–180, i.e. 0–360°) and
saturation (0–255), normalised to a probability distribution. Back projection looks
up, for every pixel of a frame, the bin of its (hue, saturation) and writes that
bin's probability into a new image, normalised to 0–255 (the paper's steps 1–3).

Normalisation choice: the paper normalises the back-projection image to [0, 255].
Here 255 is the probability of the model's most probable bin (``hist.max()``), not the
largest value that happens to occur in the frame. Scaling by the frame's own maximum
would make a white clip's score depend on what else is in view (with no yellow in the
frame, its faint matches would be stretched to 255); scaling by the model keeps one
fixed meaning for the score across frames: 255 = "as likely as the model's modal
colour".

The colour score of a region is its mean back projection *relative to the model's own*:
:data:`TAUGHT_SCORE` (200) x (mean back projection over the region) / (mean back
projection over the model's teaching box, the *self-score*). Which bin is the peak
then no longer matters, only how much of the model's own colour agreement a region
reaches: 200 = as much as the teaching box, 100 = half of it. The background around
the teaching box (a ring in the teaching frame) is taken out of the model first
(:func:`colour_model`), so the table a loose box takes in at its corners is not part
of the object's colour. See :func:`colour_model` for the method and why a loose box
and a tight one give the taught object the same score.

The bin of every frame pixel is computed once per frame (:func:`hs_bin_index`, a
(H, W) uint8 image: ``hue_bin * 16 + saturation_bin`` fits one byte exactly), so back
projecting *n* models costs *n* table lookups, not *n* colour conversions.

References
----------
Swain, M. J. and Ballard, D. H., "Color indexing", IJCV 7(1), 11-32, 1991 (histogram
back projection; histogram intersection; the ratio histogram, which weights a model's
colours down where the surroundings have them too).
The paper: "Object Identification and 3-D Position Calculation Using Eye-in-Hand Single
Camera for Robot Gripper", section III-B, steps 1–3.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = [
    "HistogramError",
    "ColourModel",
    "RING_FRACTION",
    "MIN_OBJECT_SHARE",
    "TAUGHT_SCORE",
    "HUE_BINS",
    "SAT_BINS",
    "HUE_RANGE",
    "SAT_RANGE",
    "hs_bin_index",
    "hs_histogram",
    "back_projection_lut",
    "back_project",
    "back_project_bins",
    "histogram_image",
    "background_ring",
    "remove_background",
    "mean_back_projection",
    "colour_model",
]

HUE_BINS = 16
SAT_BINS = 16
HUE_RANGE = 180  # OpenCV's 8-bit hue: degrees / 2
SAT_RANGE = 256

# Bin of each 8-bit hue value, as cv2.calcHist with ranges [0, 180] computes it.
_HUE_BIN = np.minimum(np.arange(256) * HUE_BINS // HUE_RANGE, HUE_BINS - 1).astype(np.uint8)
_HUE_ROW = (_HUE_BIN << 4).astype(np.uint8)  # hue bin times SAT_BINS, the flat-index row

#: Width of the background ring around a teaching box, as a fraction of the box's
#: width (left and right) and height (above and below); at least ``_RING_MIN_PX``.
RING_FRACTION = 0.25
_RING_MIN_PX = 4
#: A ring with fewer pixels than this fraction of the box's is no background estimate
#: (the box fills the image).
_RING_MIN_AREA = 0.1
#: When less than this share of a box's pixels is left as object once its background
#: is removed, the object has the colours of its surroundings: the model is then the
#: whole box's histogram, and :attr:`ColourModel.background_like` says so.
MIN_OBJECT_SHARE = 0.1

#: The colour score of a region that agrees with a model as much as the model's own
#: teaching box does (score = TAUGHT_SCORE x mean back projection / self-score). Not
#: 255: a region can agree more than the box did (more of the object's colour in the
#: outline's corners, noise), and keeping it under 255 leaves that room on the 0-255
#: scale that thresholds are set on; and thresholds stored by the first version (where
#: an object scored about 170-220 on itself and the default was 120) keep about their
#: meaning.
TAUGHT_SCORE = 200.0


class HistogramError(ValueError):
    """Bad input to a histogram function; the message names what arrived."""


def _check_bgr(image: np.ndarray, what: str = "image") -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise HistogramError(f"{what} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise HistogramError(f"{what} must be (H, W, 3) uint8 BGR, got shape {image.shape} "
                         f"dtype {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise HistogramError(f"{what} is empty: shape {image.shape}")
    return image


def _check_hist(hist: np.ndarray) -> np.ndarray:
    hist = np.asarray(hist)
    if hist.shape != (HUE_BINS, SAT_BINS):
        raise HistogramError(f"histogram must be ({HUE_BINS}, {SAT_BINS}), got shape {hist.shape}")
    if not np.all(np.isfinite(hist)) or np.any(hist < 0):
        raise HistogramError("histogram must hold finite, non-negative values")
    return hist


def hs_bin_index(image_bgr: np.ndarray) -> np.ndarray:
    """Histogram bin of every pixel: ``hue_bin * 16 + saturation_bin``.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        A BGR image.

    Returns
    -------
    (H, W) uint8
        The flat H–S bin index of each pixel, 0–255.

    Examples
    --------
    >>> import numpy as np
    >>> px = np.array([[[0, 255, 255]]], dtype=np.uint8)   # BGR yellow: hue 30, sat 255
    >>> int(hs_bin_index(px)[0, 0]) == (30 * 16 // 180) * 16 + 15
    True
    """
    _check_bgr(image_bgr)
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    # 256 / 16 = 16 saturation values per bin, so the saturation bin is s >> 4.
    return _HUE_ROW[hsv[..., 0]] | (hsv[..., 1] >> 4)


def hs_histogram(image_bgr: np.ndarray, *, mask: np.ndarray | None = None) -> np.ndarray:
    """The 16 x 16 hue–saturation histogram of an image, as probabilities.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        The model crop, BGR.
    mask : (H, W) bool or uint8, optional
        Pixels to count (non-zero); all pixels when omitted.

    Returns
    -------
    (16, 16) float64
        ``hist[h, s]``: the fraction of counted pixels whose hue falls in bin ``h``
        (of 0–180) and saturation in bin ``s`` (of 0–255). Sums to 1.

    Raises
    ------
    HistogramError
        If the image is not (H, W, 3) uint8, the mask does not match it, or the mask
        selects no pixel.
    """
    idx = hs_bin_index(image_bgr)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != idx.shape:
            raise HistogramError(f"mask must be {idx.shape}, got {mask.shape}")
        idx = idx[mask.astype(bool)]
        if idx.size == 0:
            raise HistogramError("mask selects no pixel")
    counts = np.bincount(idx.ravel(), minlength=HUE_BINS * SAT_BINS).astype(np.float64)
    return (counts / counts.sum()).reshape(HUE_BINS, SAT_BINS)


def back_projection_lut(hist: np.ndarray) -> np.ndarray:
    """The 256-entry table bin -> back-projection value (0–255) of a model.

    Parameters
    ----------
    hist : (16, 16) float
        A hue–saturation histogram (any non-negative scale).

    Returns
    -------
    (256,) uint8
        ``round(255 * hist / hist.max())``, flattened in :func:`hs_bin_index` order;
        all zeros for an all-zero histogram.
    """
    hist = _check_hist(hist).astype(np.float64)
    peak = hist.max()
    if peak <= 0:
        return np.zeros(HUE_BINS * SAT_BINS, dtype=np.uint8)
    return np.round(hist.ravel() * (255.0 / peak)).astype(np.uint8)


def back_project_bins(bin_index: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Back projection from a precomputed bin image (the per-frame fast path).

    Parameters
    ----------
    bin_index : (H, W) uint8
        From :func:`hs_bin_index`.
    lut : (256,) uint8
        From :func:`back_projection_lut`.

    Returns
    -------
    (H, W) uint8
        The back-projection image, 0–255.
    """
    if bin_index.dtype != np.uint8 or bin_index.ndim != 2:
        raise HistogramError(f"bin_index must be (H, W) uint8, got shape {bin_index.shape} "
                         f"dtype {bin_index.dtype}")
    if lut.shape != (256,) or lut.dtype != np.uint8:
        raise HistogramError(f"lut must be (256,) uint8, got shape {lut.shape} dtype {lut.dtype}")
    return lut[bin_index]  # step 1-2: bin lookup per pixel; step 3: lut is pre-normalised


def back_project(image_bgr: np.ndarray, hist: np.ndarray) -> np.ndarray:
    """Back-project a hue–saturation histogram over an image (paper, III-B, steps 1–3).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        The frame, BGR.
    hist : (16, 16) float
        The model's histogram (from :func:`hs_histogram`).

    Returns
    -------
    (H, W) uint8
        Each pixel holds its bin's probability, scaled so that the model's most
        probable bin is 255 (see the module notes on normalisation).
    """
    return back_project_bins(hs_bin_index(image_bgr), back_projection_lut(hist))


def histogram_image(hist: np.ndarray, *, cell_px: int = 12) -> np.ndarray:
    """Draw a histogram for a teach preview: one cell per bin, hue down, saturation across.

    Each cell has its bin's centre hue and saturation; its brightness is the bin's
    probability relative to the largest bin, so empty bins are black.

    Parameters
    ----------
    hist : (16, 16) float
        A hue–saturation histogram.
    cell_px : int, keyword-only
        Side of one cell in pixels.

    Returns
    -------
    (16 * cell_px, 16 * cell_px, 3) uint8
        A BGR image: row = hue bin, column = saturation bin.
    """
    if int(cell_px) < 1:
        raise HistogramError(f"cell_px must be >= 1, got {cell_px!r}")
    value = back_projection_lut(hist).reshape(HUE_BINS, SAT_BINS)
    hue = ((np.arange(HUE_BINS) + 0.5) * HUE_RANGE / HUE_BINS).astype(np.uint8)
    sat = ((np.arange(SAT_BINS) + 0.5) * SAT_RANGE / SAT_BINS).astype(np.uint8)
    hsv = np.empty((HUE_BINS, SAT_BINS, 3), dtype=np.uint8)
    hsv[..., 0] = hue[:, None]
    hsv[..., 1] = sat[None, :]
    hsv[..., 2] = value
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    return np.repeat(np.repeat(bgr, int(cell_px), axis=0), int(cell_px), axis=1)


# ----------------------------------------------------------------- the object's colour

def _check_roi(roi, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    try:
        vals = [int(v) for v in roi]
    except (TypeError, ValueError):
        raise HistogramError(f"roi must be four integers x, y, w, h; got {roi!r}") from None
    if len(vals) != 4:
        raise HistogramError(f"roi must be four integers x, y, w, h; got {roi!r}")
    x, y, w, h = vals
    hh, ww = shape[:2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > ww or y + h > hh:
        raise HistogramError(f"roi {tuple(vals)} is empty or not inside the {ww}x{hh} image")
    return x, y, w, h


def background_ring(image_bgr: np.ndarray, roi, *, ring: float = RING_FRACTION
                    ) -> tuple[np.ndarray, int] | None:
    """The H–S histogram of a ring just outside a box: the background around it.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        The whole teaching frame.
    roi : (x, y, w, h)
        The box, pixels, wholly inside the image.
    ring : float, keyword-only
        Ring width as a fraction of the box's width (left and right) and height (above
        and below), at least 4 px; clipped at the image border.

    Returns
    -------
    ((16, 16) float64, int) or None
        The ring's histogram (sums to 1) and its pixel count; None when the ring inside
        the image has fewer pixels than a tenth of the box (the box fills the image).

    Raises
    ------
    HistogramError
        Bad image, ROI or ring width.
    """
    img = _check_bgr(image_bgr)
    x, y, w, h = _check_roi(roi, img.shape)
    if isinstance(ring, bool) or not isinstance(ring, (int, float)) \
            or not (np.isfinite(ring) and ring > 0):
        raise HistogramError(f"ring must be a positive fraction, got {ring!r}")
    mx, my = max(_RING_MIN_PX, round(ring * w)), max(_RING_MIN_PX, round(ring * h))
    hh, ww = img.shape[:2]
    x0, y0 = max(0, x - mx), max(0, y - my)
    x1, y1 = min(ww, x + w + mx), min(hh, y + h + my)
    mask = np.ones((y1 - y0, x1 - x0), bool)
    mask[y - y0:y - y0 + h, x - x0:x - x0 + w] = False
    n = int(mask.sum())
    if n < _RING_MIN_AREA * w * h:
        return None
    return hs_histogram(img[y0:y1, x0:x1], mask=mask), n


def remove_background(box_hist: np.ndarray, ring_hist: np.ndarray) -> tuple[np.ndarray, float]:
    """Take the background out of a box's histogram: the part the ring's histogram covers.

    The box is read as a mixture ``f * background + (1 - f) * object`` and the ring
    around it as ``(1 - q) * background + q * other`` (``other``: whatever else lies
    around the box, a neighbouring object). Where the object's colours and the
    background's fall in different bins, the box's background part in each bin is
    ``min(box, ring)`` (as long as ``f <= 1 - q``), so the object is
    ``box - min(box, ring)`` and the background share is the histogram intersection
    ``f = sum(min(box, ring))``, Swain & Ballard's match measure. A neighbour in the
    ring takes nothing away (the box has none of its colours), and the table's
    sampling noise between box and ring is taken out with it. Colours the object
    shares with its background are taken down by up to the background's weight there:
    they could not separate the object from its background anyway (the reasoning of
    Swain & Ballard's ratio histogram, which weights such colours down).

    Parameters
    ----------
    box_hist, ring_hist : (16, 16) float
        Histograms of the box and of the ring around it (any positive scale; each is
        normalised to sum 1 here).

    Returns
    -------
    object_hist : (16, 16) float64
        What is left for the object, *not* renormalised: it sums to ``1 - share``
        (0 when the box is all background).
    share : float
        The background share ``f`` in [0, 1].

    Raises
    ------
    HistogramError
        A histogram of another shape, with negative or non-finite values, or all zero.

    Examples
    --------
    >>> import numpy as np
    >>> table = np.zeros((16, 16)); table[1, 2] = 1.0
    >>> box = np.zeros((16, 16)); box[1, 2] = 0.3; box[2, 13] = 0.7
    >>> obj, f = remove_background(box, table)
    >>> round(f, 6), round(float(obj[2, 13]), 6), float(obj[1, 2])
    (0.3, 0.7, 0.0)
    """
    hists = []
    for what, hist in (("box", box_hist), ("ring", ring_hist)):
        hist = _check_hist(hist).astype(np.float64)
        total = hist.sum()
        if total <= 0:
            raise HistogramError(f"the {what} histogram is all zero (no pixel counted)")
        hists.append(hist / total)
    box, around = hists
    covered = np.minimum(box, around)
    return box - covered, float(covered.sum())


def mean_back_projection(bin_index: np.ndarray, lut: np.ndarray, *,
                         mask: np.ndarray | None = None) -> float:
    """Mean back projection (0–255, the paper's scale) over an image or its masked pixels.

    Parameters
    ----------
    bin_index : (H, W) uint8
        From :func:`hs_bin_index`.
    lut : (256,) uint8
        From :func:`back_projection_lut`.
    mask : (H, W) bool, optional
        The pixels to average (all when omitted).

    Raises
    ------
    HistogramError
        Bad arrays, or a mask that selects no pixel.
    """
    values = back_project_bins(bin_index, lut)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != values.shape:
            raise HistogramError(f"mask must be {values.shape}, got {mask.shape}")
        values = values[mask]
    if values.size == 0:
        raise HistogramError("no pixel to average the back projection over")
    return float(values.mean())


@dataclass(frozen=True)
class ColourModel:
    """An object's colour model, taught from a box, and its self-check.

    Attributes
    ----------
    histogram : (16, 16) float64
        The object's H–S probabilities (sum 1), the background taken out.
    box_histogram : (16, 16) float64
        The whole box's.
    ring_histogram : (16, 16) float64 or None
        The ring around the box (None when the box fills the image).
    ring_px : int
        Pixels in the ring (0 without one).
    background_share : float or None
        Estimated share of the box's pixels that are background, [0, 1]; None without
        a ring.
    background_like : bool
        The box is (almost) all background colours: less than
        :data:`MIN_OBJECT_SHARE` was left, so ``histogram`` is the whole box's and the
        colour check cannot tell this object from its surroundings.
    self_score : float
        Mean back projection of ``histogram`` over the box's pixels, 0–255 (> 0): the
        denominator of every colour score (:mod:`services.vision.identify`).
    ring_score : float or None
        The ring's colour score, ``TAUGHT_SCORE x its mean back projection /
        self_score``: what the surroundings would score against the model (the taught
        box scores :data:`TAUGHT_SCORE`). None without a ring.
    """

    histogram: np.ndarray = field(repr=False)
    box_histogram: np.ndarray = field(repr=False)
    ring_histogram: np.ndarray | None = field(repr=False)
    ring_px: int
    background_share: float | None
    background_like: bool
    self_score: float
    ring_score: float | None

    @property
    def object_share(self) -> float:
        """Share of the box's pixels taken as the object's (1 without a ring)."""
        return 1.0 if self.background_share is None else 1.0 - self.background_share


def colour_model(image_bgr: np.ndarray, roi, *, ring: float = RING_FRACTION) -> ColourModel:
    """Teach the colour of the object in a box, without the background around it.

    1. The box's histogram and the histogram of a ring just outside it
       (:func:`background_ring`); the background share is removed
       (:func:`remove_background`).
    2. The self-score: the mean back projection of the object's histogram over every
       pixel of the box, background included.

    Identification projects the box's outline onto each candidate (the outline is the
    homography image of the crop's corners), so an instance of the taught object fills
    its outline as the object filled the box, table corners and all. Its mean back
    projection is then about the self-score whatever the box: table pixels score about
    0 in both (their bins were taken out), and the peak bin cancels in the ratio. A
    score of ``TAUGHT_SCORE x mean / self-score`` therefore means "this share of the
    model's own colour agreement", independent of how loose the box was or which bin
    is the peak. An object of the same print in other colours scores only for the
    colours it shares with what is left of the model.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        The whole teaching frame (not modified).
    roi : (x, y, w, h)
        The operator's box, wholly inside the image.
    ring : float, keyword-only
        See :func:`background_ring`.

    Returns
    -------
    ColourModel

    Raises
    ------
    HistogramError
        Bad image, ROI or ring width.

    References
    ----------
    Swain & Ballard 1991 (histogram intersection, section 3.1; ratio histogram,
    section 4.1), read as a two-part mixture of object and background colours.
    """
    img = _check_bgr(image_bgr)
    x, y, w, h = _check_roi(roi, img.shape)
    box_bins = hs_bin_index(img[y:y + h, x:x + w])
    counts = np.bincount(box_bins.ravel(), minlength=HUE_BINS * SAT_BINS).astype(np.float64)
    box = (counts / counts.sum()).reshape(HUE_BINS, SAT_BINS)
    around = background_ring(img, (x, y, w, h), ring=ring)
    obj, share, background_like = box, None, False
    if around is not None:
        kept, share = remove_background(box, around[0])
        if kept.sum() < MIN_OBJECT_SHARE:
            background_like = True      # nothing of its own: keep the whole box
        else:
            obj = kept / kept.sum()
    lut = back_projection_lut(obj)
    self_score = mean_back_projection(box_bins, lut)
    ring_score = None
    if around is not None:
        # mean back projection over the ring = the ring histogram weighted by the table
        ring_mean = float(np.dot(around[0].ravel(), lut.astype(np.float64)))
        ring_score = TAUGHT_SCORE * ring_mean / self_score
    for a in (obj, box) + (() if around is None else (around[0],)):
        a.setflags(write=False)
    return ColourModel(obj, box, None if around is None else around[0],
                       0 if around is None else around[1],
                       None if share is None else float(share), background_like,
                       self_score, ring_score)
