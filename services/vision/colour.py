"""A colour check that survives the camera's exposure and white balance.

The paper's check (:mod:`services.vision.histogram`) back-projects a 16 x 16 hue–
saturation histogram. Two things break it under real light:

1. **The light's colour and the camera's white balance** multiply each channel by its
   own gain. Hue and saturation are invariant to one common gain (exposure) but not to
   per-channel gains: a 4-8 % white-balance shift turns a white object's pixels from
   "no hue" into a definite, wrong hue, and moves a weakly coloured object's hue by a
   whole bin.
2. **Pixels whose hue means nothing** — low saturation, near black, clipped — vote with
   an arbitrary hue (Gevers & Smeulders 1999: hue is unstable near the achromatic axis;
   its uncertainty grows as the sensor noise over the pixel's chroma).

The decision here therefore uses more than the paper's 16 x 16 bins:

* **Colour constancy against the surroundings** (von Kries diagonal model, gray-world
  estimate): the illuminant of a frame is estimated as the per-channel median of its
  well-exposed pixels (:func:`illuminant`; the background dominates a view, and a
  median ignores the objects on it). The model keeps the teaching frame's estimate;
  a frame is corrected by ``reference / estimate`` per channel before its pixels are
  binned (:func:`balance_gains`). When fewer than :data:`MIN_USABLE_SHARE` of a
  frame's pixels are well exposed (an over-exposed frame: the background clips), no
  correction is made: exposure alone does not change hue and saturation.
* **An achromatic bin**: a pixel whose chroma (max - min channel, after correction) is
  under :data:`MIN_CHROMA` grey levels (scaled by the correction's gain, i.e. in the
  sensor's own noise units), or whose saturation is under :data:`MIN_SATURATION` (what a
  residual light error of a few percent can fake), has no reliable hue: it votes for
  one extra bin, "achromatic", instead of an arbitrary hue. A white or grey object is
  then "mostly achromatic", whatever hue its noise would have shown.
* **Clipped pixels do not vote**: a pixel with one or two channels at the sensor's top
  (:data:`CLIP_LEVEL`) has lost its true channel ratio, so its hue is wrong; it is left
  out of histograms and scores (a pixel clipped in all three is white: achromatic).

Bins are ``hue_bin * 16 + saturation_bin`` (0-255, the paper's), :data:`ACHROMATIC`
(256) and :data:`IGNORED` (257, not counted). The score keeps the paper's scale:
``TAUGHT_SCORE x mean back projection over the region / the model's own over its
teaching box``. The background around the teaching box is taken out of the model as
in :func:`services.vision.histogram.remove_background` (box - min(box, ring)).

References
----------
Swain, M. J. and Ballard, D. H., "Color indexing", IJCV 7(1), 1991.
Gevers, T. and Smeulders, A. W. M., "Color-based object recognition", Pattern
Recognition 32(3), 1999 (hue and saturation invariants; their instability at low
saturation).
Buchsbaum, G., "A spatial processor model for object colour perception", J. Franklin
Inst. 310, 1980 (gray world); von Kries' coefficient law (diagonal correction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from services.vision.histogram import TAUGHT_SCORE, HistogramError

__all__ = [
    "ACHROMATIC",
    "IGNORED",
    "N_BINS",
    "MIN_CHROMA",
    "MIN_SATURATION",
    "CLIP_LEVEL",
    "MIN_USABLE_SHARE",
    "DECISION_TEXT",
    "illuminant",
    "balance_gains",
    "light_bins",
    "light_lut",
    "bin_histogram",
    "region_mean",
    "LightColour",
    "light_colour_model",
]

ACHROMATIC = 256
IGNORED = 257
#: Bins of a light-stable histogram: 256 hue-saturation bins and the achromatic one.
N_BINS = 257
#: Chroma (max - min channel, grey levels) under which a pixel's hue is noise: the range
#: of three channels with the renderer's and a webcam's noise (sigma about 2 levels, JPEG
#: chroma on top) stays under it in 99.9 % of grey pixels.
MIN_CHROMA = 14.0
#: Saturation under which a pixel is taken as achromatic: a residual light error of a
#: few percent per channel gives a grey pixel about that much saturation.
MIN_SATURATION = 0.1
#: A channel at or above this level is clipped (its value is a bound, not a measure).
CLIP_LEVEL = 250
#: Darkest channel a pixel must have to count for the illuminant estimate.
_DARK_LEVEL = 16
#: The illuminant estimate needs at least this share of a frame's sampled pixels to be
#: well exposed (no channel clipped, none dark); otherwise no correction is made.
MIN_USABLE_SHARE = 0.25
_STEP = 4  # every 4th pixel in x and y is enough for a median

#: What the decision uses, for the teach dialog and the overlay's legend.
DECISION_TEXT = ("colour decision: 16 x 16 hue-saturation bins plus an achromatic bin "
                 "(grey, white, black, low-saturation pixels), on a frame corrected to "
                 "the teaching light (gray-world white balance); clipped pixels do not vote")


def _check_bgr(image, what: str = "image") -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 \
            or image.shape[2] != 3 or 0 in image.shape:
        raise HistogramError(f"{what} must be (H, W, 3) uint8 BGR, got "
                             f"{getattr(image, 'shape', type(image).__name__)} "
                             f"{getattr(image, 'dtype', '')}")
    return image


def illuminant(frame_bgr: np.ndarray) -> np.ndarray | None:
    """Gray-world estimate of a frame's light: per-channel median of its well-exposed
    pixels, (3,) float64 B, G, R; None when fewer than :data:`MIN_USABLE_SHARE` of the
    (subsampled) pixels are well exposed.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.full((40, 40, 3), (100, 150, 200), np.uint8)
    >>> illuminant(img).tolist()
    [100.0, 150.0, 200.0]
    """
    img = _check_bgr(frame_bgr, "frame")
    px = img[::_STEP, ::_STEP].reshape(-1, 3)
    ok = (px.max(1) < CLIP_LEVEL) & (px.min(1) >= _DARK_LEVEL)
    if ok.sum() < MIN_USABLE_SHARE * len(px) or not ok.any():
        return None
    return np.median(px[ok], axis=0).astype(np.float64)


def balance_gains(reference, estimate) -> np.ndarray:
    """(3,) von Kries gains that take a frame of light ``estimate`` to the light
    ``reference`` (both (3,) B, G, R or None); ones when either is None."""
    if reference is None or estimate is None:
        return np.ones(3)
    ref, est = np.asarray(reference, float), np.asarray(estimate, float)
    if ref.shape != (3,) or est.shape != (3,) or not (np.all(ref > 0) and np.all(est > 0)):
        return np.ones(3)
    return ref / est


def light_bins(image_bgr: np.ndarray, gains=None) -> np.ndarray:
    """Light-stable bin of every pixel, (H, W) uint16: 0-255 hue-saturation, 256
    achromatic, 257 ignored (clipped).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        Pixels as the camera gave them (clipping is judged on these).
    gains : (3,) float, optional
        Per-channel correction (:func:`balance_gains`); none when omitted.
    """
    img = _check_bgr(image_bgr)
    g = np.ones(3) if gains is None else np.asarray(gains, dtype=np.float64).reshape(3)
    raw_max, raw_min = img.max(2), img.min(2)
    partly_clipped = (raw_max >= CLIP_LEVEL) & (raw_min < CLIP_LEVEL)
    if np.all(g == 1.0):
        f = img.astype(np.float32)
    else:
        f = np.minimum(img.astype(np.float32) * g.astype(np.float32), 255.0)
    hsv = cv2.cvtColor(f, cv2.COLOR_BGR2HSV)  # H degrees, S 0-1, V 0-255
    v, s = hsv[..., 2], hsv[..., 1]
    chroma = s * v
    noise_scale = float(max(1.0, g.mean()))
    achromatic = (chroma < MIN_CHROMA * noise_scale) | (s < MIN_SATURATION)
    hue_bin = np.minimum((hsv[..., 0] * (16.0 / 360.0)).astype(np.uint16), 15)
    sat_bin = np.minimum((s * (255.0 / 16.0)).astype(np.uint16), 15)
    bins = hue_bin * 16 + sat_bin
    bins[achromatic] = ACHROMATIC
    bins[partly_clipped] = IGNORED
    return bins


def bin_histogram(bins: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """(257,) float64 counts of the counted bins (not normalised), and how many pixels
    were counted (ignored pixels, and those outside ``mask``, are not)."""
    b = bins if mask is None else bins[np.asarray(mask, bool)]
    counts = np.bincount(b.ravel(), minlength=N_BINS + 1)[:N_BINS].astype(np.float64)
    return counts, int(counts.sum())


def light_lut(hist: np.ndarray) -> np.ndarray:
    """(258,) uint8 table bin -> back projection (255 = the model's modal bin; the
    ignored bin 0)."""
    h = np.asarray(hist, dtype=np.float64).reshape(-1)
    if h.shape != (N_BINS,) or not np.all(np.isfinite(h)) or np.any(h < 0):
        raise HistogramError(f"a light-stable histogram has {N_BINS} finite non-negative "
                             f"values, got shape {h.shape}")
    out = np.zeros(N_BINS + 1, np.uint8)
    peak = h.max()
    if peak > 0:
        out[:N_BINS] = np.round(h * (255.0 / peak)).astype(np.uint8)
    return out


def region_mean(bins: np.ndarray, lut: np.ndarray, mask: np.ndarray | None = None
                ) -> tuple[float, int]:
    """Mean back projection (0-255) over a region's counted pixels, and their number
    (0 and 0 when every pixel is ignored)."""
    b = bins if mask is None else bins[np.asarray(mask, bool)]
    b = b[b != IGNORED]
    if b.size == 0:
        return 0.0, 0
    return float(lut[b].mean()), int(b.size)


@dataclass(frozen=True)
class LightColour:
    """A model's light-stable colour, taught from a box.

    Attributes
    ----------
    histogram : (257,) float64
        The object's bins (sum 1), background taken out (the box's own when nothing
        would be left).
    reference_bgr : (3,) float64 or None
        The teaching frame's light (:func:`illuminant`); None when it was over-exposed.
    self_score : float
        Mean back projection over the box's counted pixels, 0-255 (> 0).
    ring_score : float or None
        The ring around the box scored against it (the box scores TAUGHT_SCORE).
    achromatic_share : float
        Share of the model in the achromatic bin.
    """

    histogram: np.ndarray = field(repr=False)
    reference_bgr: np.ndarray | None = field(repr=False)
    self_score: float
    ring_score: float | None
    achromatic_share: float

    @property
    def lut(self) -> np.ndarray:
        return light_lut(self.histogram)


def light_colour_model(image_bgr: np.ndarray, roi, *, ring: float = 0.25) -> LightColour:
    """Teach a light-stable colour from a box on a frame (see the module notes).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        The whole teaching frame (its light is the reference).
    roi : (x, y, w, h)
        The operator's box, inside the image.
    ring : float, keyword-only
        Width of the background ring, a fraction of the box's sides (at least 4 px).

    Raises
    ------
    HistogramError
        Bad image or ROI, or a box whose every pixel is clipped.
    """
    img = _check_bgr(image_bgr)
    x, y, w, h = (int(v) for v in roi)
    hh, ww = img.shape[:2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > ww or y + h > hh:
        raise HistogramError(f"roi {(x, y, w, h)} is empty or not inside the {ww}x{hh} image")
    mx, my = max(4, round(ring * w)), max(4, round(ring * h))
    x0, y0, x1, y1 = max(0, x - mx), max(0, y - my), min(ww, x + w + mx), min(hh, y + h + my)
    bins = light_bins(img[y0:y1, x0:x1])
    in_box = np.zeros(bins.shape, bool)
    in_box[y - y0:y - y0 + h, x - x0:x - x0 + w] = True
    box, n_box = bin_histogram(bins, in_box)
    if n_box == 0:
        raise HistogramError(f"every pixel of the box {(x, y, w, h)} is clipped: lower the "
                             "exposure and teach again")
    box /= n_box
    ring_hist, n_ring = bin_histogram(bins, ~in_box)
    obj = box
    if n_ring >= 0.1 * w * h:
        ring_hist /= n_ring
        kept = box - np.minimum(box, ring_hist)
        if kept.sum() >= 0.1:
            obj = kept / kept.sum()
    lut = light_lut(obj)
    self_score, _ = region_mean(bins, lut, in_box)
    if self_score <= 0:
        raise HistogramError("the box's light-stable colour model scores 0 on the box")
    ring_score = None
    if n_ring >= 0.1 * w * h:
        ring_score = TAUGHT_SCORE * region_mean(bins, lut, ~in_box)[0] / self_score
    obj.setflags(write=False)
    return LightColour(obj, illuminant(img), self_score, ring_score,
                       float(obj[ACHROMATIC]))
