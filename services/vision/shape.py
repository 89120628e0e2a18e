"""The taught object's outline inside its teaching box: the direction of its short side.

A two-finger grasp closes across the object's short side. The pick sequence used to
take that side from the teaching box (the box's shorter edge), which is right only when
the box is drawn tight and square to the object. Since the colour model takes the
background out (:func:`services.vision.histogram.colour_model`), a loose box around a
turned object identifies it as well as a tight one does, so the grasp must not depend on
the box either.

:func:`object_axis` finds the object's silhouette in the crop as the pixels whose
colour the surroundings do not have: the back projection of the ring's hue–saturation
histogram (Swain & Ballard's back projection, used the other way round) is low there.
A morphological opening removes speckles and colour fringes, the largest connected
region is kept with its holes filled (its outer contour) and closed, and its minimum-area
rectangle (``cv2.minAreaRect``, rotating calipers on the convex hull) tells which side is
the short one. The rectangle turns with every pixel a corner of the silhouette gains or
loses, so the direction itself is taken from the image's edges along the silhouette: the
colour gradients there vote for the rectangle's two perpendicular directions
(``exp(4i theta)``, weighted by gradient energy). Qt-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.histogram import back_project_bins, back_projection_lut, hs_bin_index

__all__ = ["ObjectAxis", "object_axis", "MIN_FILL", "MIN_ELONGATION", "MIN_RECTANGULARITY",
           "MAX_BORDER_SHARE", "BACKGROUND_LEVEL"]

#: The silhouette must cover at least this share of the crop.
MIN_FILL = 0.15
#: Long side / short side below this: a square-ish object, whose short side is not
#: defined well enough to choose a grasp by.
MIN_ELONGATION = 1.15
#: The silhouette must fill at least this share of its minimum-area rectangle: the
#: objects the gripper takes are boxes seen from above. What a box drawn inside the
#: object leaves (its print, where the ring holds the object's own colour) is ragged.
#: A whole clip on the stream's JPEG frames fills 0.79-0.88 of it (dark print on its
#: edge bites into the silhouette); none of 360 boxes drawn inside it reached 0.7.
MIN_RECTANGULARITY = 0.7
#: At most this share of the crop's border may lie on the silhouette: an object boxed
#: whole lies inside its box, touching it at most at a few points.
MAX_BORDER_SHARE = 0.1
#: Pixels whose back projection against the ring's histogram (0–255, the ring's most
#: frequent colour = 255) is at or above this are taken as background.
BACKGROUND_LEVEL = 32
#: The image's edge direction replaces the silhouette rectangle's when the two differ by
#: at most this (the rectangle is off by up to 3 deg on JPEG frames).
MAX_EDGE_DISAGREEMENT_DEG = 10.0
#: The edges must agree on one rectangle's directions at least this much (|mean of
#: exp(4i theta)| weighted by gradient energy; 1 = all edges along two perpendicular
#: directions, about 0 = no preferred direction).
MIN_EDGE_COHERENCE = 0.3

_OPEN_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_CLOSE_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
_BAND_KERNEL = np.ones((7, 7), np.uint8)


@dataclass(frozen=True)
class ObjectAxis:
    """The object's silhouette rectangle in crop coordinates (x right, y down).

    Attributes
    ----------
    short_axis_deg : float
        Direction of the short side, degrees in [0, 180).
    long_px, short_px : float
        Sides of the minimum-area rectangle, pixels.
    fill : float
        Silhouette area / crop area.
    centre_px : (float, float)
        The object's centre: midway between its edges in the image when they are clear
        (:func:`_edge_centre`), else the silhouette rectangle's centre.
    """

    short_axis_deg: float
    long_px: float
    short_px: float
    fill: float
    centre_px: tuple[float, float]

    @property
    def elongation(self) -> float:
        return self.long_px / max(self.short_px, 1e-9)


def _band_gradients(crop: np.ndarray, silhouette: np.ndarray):
    """Pixels of a 7 px band on the silhouette's outline, and the crop's colour gradients
    there: ``(points (N, 2) float x, y; gx, gy (N, 3))`` (Sobel, after a 1.5 px Gaussian)."""
    band = cv2.dilate(silhouette, _BAND_KERNEL) - cv2.erode(silhouette, _BAND_KERNEL)
    img = cv2.GaussianBlur(crop, (0, 0), 1.5).astype(np.float32)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    ys, xs = np.nonzero(band)
    return (np.stack([xs, ys], 1).astype(np.float64), gx[ys, xs].astype(np.float64),
            gy[ys, xs].astype(np.float64))


def _edge_direction(gx: np.ndarray, gy: np.ndarray) -> float | None:
    """Normal direction (degrees, modulo 90) of the image's edges along the silhouette.

    The band's gradients (:func:`_band_gradients`, all three colour channels) vote with
    their squared magnitude for ``exp(4i theta)``: a rectangle's four sides all point the
    same way modulo 90 deg, and what else lies in the band (print, the fringe JPEG
    leaves) points every way and cancels. None if the votes do not agree
    (:data:`MIN_EDGE_COHERENCE`).
    """
    energy = gx * gx + gy * gy
    total = float(energy.sum())
    if not total > 0:
        return None
    vote = complex(np.sum(energy * np.exp(4j * np.arctan2(gy, gx))))
    if abs(vote) < MIN_EDGE_COHERENCE * total:
        return None
    return math.degrees(math.atan2(vote.imag, vote.real)) / 4.0


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    c = np.cumsum(w[order])
    return float(x[order][min(int(np.searchsorted(c, c[-1] / 2.0)), len(x) - 1)])


def _edge_centre(points, gx, gy, short_deg: float, start) -> tuple[float, float] | None:
    """The rectangle's centre from its four edges in the image.

    Along each of the rectangle's two directions, the band pixels whose gradient points
    that way (an edge across it: at least 4x the energy of the other direction) are
    split at the silhouette rectangle's centre ``start``; the gradient-energy weighted
    median position on each side is that side's edge, and the centre lies midway. The
    silhouette's own rectangle is off by about 2 px on the stream's JPEG frames (print
    on an edge bites into it); this is within about 0.3 px. None if a side has no edge.
    """
    t = math.radians(short_deg)
    u = np.array([math.cos(t), math.sin(t)])
    centre = np.asarray(start, dtype=np.float64).copy()
    rel = points - centre
    for d in (u, np.array([-u[1], u[0]])):
        along = (gx * d[0] + gy * d[1]) ** 2
        across = (gx * -d[1] + gy * d[0]) ** 2
        e = along.sum(axis=1)
        edge = e > 4.0 * across.sum(axis=1)
        pos = rel @ d
        lo, hi = edge & (pos < 0), edge & (pos > 0)
        if not (lo.any() and hi.any()) or e[lo].sum() <= 0 or e[hi].sum() <= 0:
            return None
        centre = centre + d * (_weighted_median(pos[lo], e[lo])
                               + _weighted_median(pos[hi], e[hi])) / 2.0
    return float(centre[0]), float(centre[1])


def object_axis(crop_bgr: np.ndarray, ring_histogram: np.ndarray | None) -> ObjectAxis | None:
    """The direction of the object's short side in its teaching crop.

    Parameters
    ----------
    crop_bgr : (h, w, 3) uint8
        The teaching box's pixels (not modified).
    ring_histogram : (16, 16) float, or None
        Hue–saturation histogram of the ring around the box in the teaching frame
        (:attr:`services.vision.histogram.ColourModel.ring_histogram`).

    Returns
    -------
    ObjectAxis or None
        None when there is no ring histogram, or no silhouette that covers
        :data:`MIN_FILL` of the crop, lies inside it (:data:`MAX_BORDER_SHARE`), is
        rectangular (:data:`MIN_RECTANGULARITY`) and elongated enough
        (:data:`MIN_ELONGATION`) to say which side is the short one. The caller then
        falls back on the box's own short side.
    """
    if ring_histogram is None:
        return None
    crop = np.asarray(crop_bgr)
    if crop.ndim != 3 or crop.shape[2] != 3 or crop.dtype != np.uint8 or min(crop.shape[:2]) < 8:
        return None
    hist = np.asarray(ring_histogram, dtype=np.float64)
    if hist.shape != (16, 16) or not np.isfinite(hist).all() or hist.max() <= 0:
        return None
    bp = back_project_bins(hs_bin_index(crop), back_projection_lut(hist))
    mask = (bp < BACKGROUND_LEVEL).astype(np.uint8)
    h, w = mask.shape
    # speckles off: table pixels of colours the ring happens to lack, and the colour
    # fringe that JPEG's subsampled chroma leaves around the object's edges
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN_KERNEL)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (labels == best).astype(np.uint8)
    border = np.concatenate([region[0], region[-1], region[1:-1, 0], region[1:-1, -1]])
    if border.mean() > MAX_BORDER_SHARE:
        return None  # cut by the box: not the whole object
    # the outline of the largest region, its holes (print the ring also has) filled, and
    # the bites that print on the object's edge took out of it closed
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros_like(region)
    cv2.drawContours(filled, [max(contours, key=cv2.contourArea)], -1, 1, cv2.FILLED)
    filled = cv2.morphologyEx(filled, cv2.MORPH_CLOSE, _CLOSE_KERNEL)
    contours, _ = cv2.findContours(filled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=cv2.contourArea)
    area = float(cv2.contourArea(outline))
    fill = area / float(h * w)
    if fill < MIN_FILL:
        return None
    rect = cv2.minAreaRect(outline)
    corners = cv2.boxPoints(rect)
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    short, side = (e1, l1) if l1 <= l2 else (e2, l2)
    long_len = max(l1, l2)
    if long_len / max(side, 1e-9) < MIN_ELONGATION:
        return None
    if area < MIN_RECTANGULARITY * long_len * side:
        return None
    a = math.degrees(math.atan2(float(short[1]), float(short[0]))) % 180.0
    # the rectangle turns with any pixel the silhouette gains or loses at a corner (about
    # 1 deg rms on the stream's JPEG, up to 3); the object's straight edges in the image
    # itself give the direction to a tenth of that. Take it from them when they agree.
    points, gx, gy = _band_gradients(crop, filled)
    edge = _edge_direction(gx, gy)
    centre = (float(rect[0][0]), float(rect[0][1]))
    if edge is not None:
        refined = min((edge % 180.0, (edge + 90.0) % 180.0),
                      key=lambda q: abs((q - a + 90.0) % 180.0 - 90.0))
        if abs((refined - a + 90.0) % 180.0 - 90.0) <= MAX_EDGE_DISAGREEMENT_DEG:
            a = refined
            centre = _edge_centre(points, gx, gy, a, centre) or centre
    return ObjectAxis(short_axis_deg=a if a < 180.0 else 0.0, long_px=long_len,
                      short_px=side, fill=fill, centre_px=centre)
