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

The bin of every frame pixel is computed once per frame (:func:`hs_bin_index`, a
(H, W) uint8 image: ``hue_bin * 16 + saturation_bin`` fits one byte exactly), so back
projecting *n* models costs *n* table lookups, not *n* colour conversions.

References
----------
Swain, M. J. and Ballard, D. H., "Color indexing", IJCV 7(1), 1991 (histogram back
projection). The paper: "Object Identification and 3-D Position Calculation Using
Eye-in-Hand Single Camera for Robot Gripper", section III-B, steps 1–3.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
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
]

HUE_BINS = 16
SAT_BINS = 16
HUE_RANGE = 180  # OpenCV's 8-bit hue: degrees / 2
SAT_RANGE = 256

# Bin of each 8-bit hue value, as cv2.calcHist with ranges [0, 180] computes it.
_HUE_BIN = np.minimum(np.arange(256) * HUE_BINS // HUE_RANGE, HUE_BINS - 1).astype(np.uint8)
_HUE_ROW = (_HUE_BIN << 4).astype(np.uint8)  # hue bin times SAT_BINS, the flat-index row


def _check_bgr(image: np.ndarray, what: str = "image") -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{what} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what} must be (H, W, 3) uint8 BGR, got shape {image.shape} "
                         f"dtype {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{what} is empty: shape {image.shape}")
    return image


def _check_hist(hist: np.ndarray) -> np.ndarray:
    hist = np.asarray(hist)
    if hist.shape != (HUE_BINS, SAT_BINS):
        raise ValueError(f"histogram must be ({HUE_BINS}, {SAT_BINS}), got shape {hist.shape}")
    if not np.all(np.isfinite(hist)) or np.any(hist < 0):
        raise ValueError("histogram must hold finite, non-negative values")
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
    ValueError
        If the image is not (H, W, 3) uint8, the mask does not match it, or the mask
        selects no pixel.
    """
    idx = hs_bin_index(image_bgr)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != idx.shape:
            raise ValueError(f"mask must be {idx.shape}, got {mask.shape}")
        idx = idx[mask.astype(bool)]
        if idx.size == 0:
            raise ValueError("mask selects no pixel")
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
        raise ValueError(f"bin_index must be (H, W) uint8, got shape {bin_index.shape} "
                         f"dtype {bin_index.dtype}")
    if lut.shape != (256,) or lut.dtype != np.uint8:
        raise ValueError(f"lut must be (256,) uint8, got shape {lut.shape} dtype {lut.dtype}")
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
        raise ValueError(f"cell_px must be >= 1, got {cell_px!r}")
    value = back_projection_lut(hist).reshape(HUE_BINS, SAT_BINS)
    hue = ((np.arange(HUE_BINS) + 0.5) * HUE_RANGE / HUE_BINS).astype(np.uint8)
    sat = ((np.arange(SAT_BINS) + 0.5) * SAT_RANGE / SAT_BINS).astype(np.uint8)
    hsv = np.empty((HUE_BINS, SAT_BINS, 3), dtype=np.uint8)
    hsv[..., 0] = hue[:, None]
    hsv[..., 1] = sat[None, :]
    hsv[..., 2] = value
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    return np.repeat(np.repeat(bgr, int(cell_px), axis=0), int(cell_px), axis=1)
