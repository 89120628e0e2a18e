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
region is kept with its holes filled (its outer contour), and its minimum-area rectangle (``cv2.minAreaRect``, rotating calipers
on the convex hull) gives the short side. Qt-free.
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
MIN_RECTANGULARITY = 0.8
#: At most this share of the crop's border may lie on the silhouette: an object boxed
#: whole lies inside its box, touching it at most at a few points.
MAX_BORDER_SHARE = 0.1
#: Pixels whose back projection against the ring's histogram (0–255, the ring's most
#: frequent colour = 255) is at or above this are taken as background.
BACKGROUND_LEVEL = 32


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
        The rectangle's centre.
    """

    short_axis_deg: float
    long_px: float
    short_px: float
    fill: float
    centre_px: tuple[float, float]

    @property
    def elongation(self) -> float:
        return self.long_px / max(self.short_px, 1e-9)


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
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN,
                            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (labels == best).astype(np.uint8)
    border = np.concatenate([region[0], region[-1], region[1:-1, 0], region[1:-1, -1]])
    if border.mean() > MAX_BORDER_SHARE:
        return None  # cut by the box: not the whole object
    # the outline of the largest region, its holes (print the ring also has) filled
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=cv2.contourArea)
    area = float(cv2.contourArea(outline))
    fill = area / float(h * w)
    if fill < MIN_FILL:
        return None
    rect = cv2.minAreaRect(outline)
    corners = cv2.boxPoints(rect)
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    short, long_, side = (e1, e2, l1) if l1 <= l2 else (e2, e1, l2)
    long_len = max(l1, l2)
    if long_len / max(side, 1e-9) < MIN_ELONGATION:
        return None
    if area < MIN_RECTANGULARITY * long_len * side:
        return None
    a = math.degrees(math.atan2(float(short[1]), float(short[0]))) % 180.0
    return ObjectAxis(short_axis_deg=a if a < 180.0 else 0.0, long_px=long_len,
                      short_px=side, fill=fill,
                      centre_px=(float(rect[0][0]), float(rect[0][1])))
