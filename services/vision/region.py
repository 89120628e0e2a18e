"""Identification of texture-poor objects: the colour region and its outline shape.

A plain block, a rod on a uniform table or anything else with too few keypoints for
a homography is found as the paper finds colour, then checked by its shape:

1. The frame, corrected to the teaching light, is binned and back-projected against
   the model's light-stable colour (:mod:`services.vision.colour`); pixels at or above
   :data:`REGION_LEVEL` are the model's colour. At half resolution, opened, split into
   connected regions (candidates, largest first).
2. Each candidate of plausible size (the model's silhouette area times a scale in
   :data:`SCALE_RANGE` squared) is segmented again at full resolution in its box, its
   darker side faces left out (:data:`TOP_FACE_LEVEL`), its holes filled. A region cut
   by the image border is fitted to its part in view (centre, angle and scale
   hill-climbed on the overlap). Its scale is ``sqrt(area / model area)``; its rotation is found from
   the principal axes of both silhouettes (second-order central moments: the axis
   direction modulo 180 deg; both directions are tried) or, for a silhouette that is
   not elongated, by trying every :data:`SWEEP_STEP_DEG` and refining. The model's
   silhouette is turned and scaled onto the candidate at each angle and the overlap is
   measured (intersection over union); the best angle wins.
3. A candidate whose overlap reaches :data:`MIN_SHAPE_IOU` is the object: its centre,
   in-plane angle and outline come from the similarity transform (rotation, scale,
   translation) that maps the model crop onto it, written as a 3 x 3 matrix so that
   everything downstream (overlays, the pick, the stereo position) reads it as it
   reads a feature match's homography.

The colour gate is the features path's (:mod:`services.vision.identify`). Qt-free.

References
----------
Swain & Ballard 1991 (back projection to locate an object by colour); Hu, M.-K.,
"Visual pattern recognition by moment invariants", IRE Trans. Inf. Theory 8, 1962
(central moments; principal axis); Jaccard's index as the shape agreement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from services.vision.colour import light_bins

__all__ = ["ShapeTemplate", "shape_template", "template_from_outline", "RegionCandidate", "find_regions",
           "REGION_LEVEL", "MIN_SHAPE_IOU", "SCALE_RANGE", "MIN_TEMPLATE_FILL"]

#: Back projection (0-255, the model's modal bin = 255) at or above which a pixel has
#: the model's colour.
REGION_LEVEL = 64
#: Least intersection over union of the turned, scaled model silhouette and a
#: candidate's for the candidate to be the object. The plain blocks seen anywhere in
#: the home view (side faces and lens distortion included) overlap their silhouette by
#: 0.85-0.97; a 2:1 rectangle laid on a square of the same area by 0.55.
MIN_SHAPE_IOU = 0.75
#: A region cut by the image border is taken only when at least this share of the
#: fitted outline is in view: with less, the fit trades scale against position (the
#: plain block half out of view was off by 5 px); it is then not reported.
MIN_IN_VIEW = 0.6
#: Linear scales relative to the teaching view that are searched.
SCALE_RANGE = (0.4, 2.5)
#: A template's silhouette must fill at least this share of its crop.
MIN_TEMPLATE_FILL = 0.15
#: ... and lie inside it: at most this share of the crop's border on the silhouette (a
#: box inside a larger object, or on the table, is all "object" up to its border).
MAX_TEMPLATE_BORDER = 0.1
#: Elongation (long / short principal axis) above which the principal axis gives the
#: rotation; below it the rotation is swept.
_ELONGATED = 1.15
#: The object's region may touch the teaching window's border only this much (more: it is
#: the background, or runs out of view).
_WINDOW_BORDER = 0.025
SWEEP_STEP_DEG = 6.0
_OPEN = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
#: The top face is the region's bright part: pixels at least this share of the region's
#: 90th-percentile brightness (max channel). Side faces, seen obliquely and lit from
#: above, are darker (the sim's at 0.55 of the top); they would pull the centre sideways
#: by the parallax between the two views and bias the 3-D position.
TOP_FACE_LEVEL = 0.75


def _top_face(mask: np.ndarray, image_bgr: np.ndarray) -> np.ndarray:
    """``mask`` (0/1) without its pixels darker than TOP_FACE_LEVEL x its p90."""
    if not mask.any():
        return mask
    v = image_bgr.max(axis=2)
    ref = float(np.percentile(v[mask.astype(bool)], 90))
    return mask & (v >= TOP_FACE_LEVEL * ref).astype(np.uint8)


def _filled_largest(mask: np.ndarray) -> np.ndarray | None:
    """The largest 8-connected region of a 0/1 mask, its holes filled (uint8 0/1)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    out = np.zeros_like(mask)
    cv2.drawContours(out, [max(contours, key=cv2.contourArea)], -1, 1, cv2.FILLED)
    return out


def _moments(mask: np.ndarray):
    """(centroid (2,), area, axis angle deg mod 180, elongation) of a 0/1 mask."""
    m = cv2.moments(mask, binaryImage=True)
    area = m["m00"]
    if area <= 0:
        return None
    c = np.array([m["m10"] / area, m["m01"] / area])
    a, b, d = m["mu20"] / area, m["mu11"] / area, m["mu02"] / area
    angle = 0.5 * math.degrees(math.atan2(2 * b, a - d))
    root = math.sqrt(max(0.0, ((a - d) / 2) ** 2 + b * b))
    l1, l2 = (a + d) / 2 + root, (a + d) / 2 - root
    elong = math.sqrt(l1 / l2) if l2 > 1e-9 else float("inf")
    return c, float(area), angle % 180.0, elong


@dataclass(frozen=True)
class ShapeTemplate:
    """A model's silhouette, in crop coordinates (it may reach beyond the crop: a box
    drawn inside the object's edges).

    Attributes
    ----------
    mask : (h, w) uint8
        1 on the object (its holes filled), read-only; its pixel (0, 0) is crop pixel
        ``origin``.
    origin : (2,) float64
    centroid : (2,) float64
        Crop pixels (x, y).
    area : float
        Pixels.
    axis_deg : float
        Principal axis direction, degrees mod 180 (x right, y down).
    elongation : float
        Long over short principal axis.
    outline : (N, 2) float64
        The silhouette's outer contour, crop pixels (what a model file stores).
    """

    mask: np.ndarray = field(repr=False)
    origin: np.ndarray = field(repr=False)
    centroid: np.ndarray = field(repr=False)
    area: float
    axis_deg: float
    elongation: float
    outline: np.ndarray = field(repr=False)


def template_from_outline(outline) -> ShapeTemplate | None:
    """Rasterise a stored outline ((N, 2) crop pixels) into a :class:`ShapeTemplate`."""
    pts = np.asarray(outline, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3 or not np.all(np.isfinite(pts)):
        return None
    origin = np.floor(pts.min(0)) - 1
    size = (np.ceil(pts.max(0)) - origin + 2).astype(int)
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(mask, [np.round((pts - origin) * 16).astype(np.int32)], 1, cv2.LINE_8,
                 shift=4)
    mom = _moments(mask)
    if mom is None:
        return None
    c, area, axis, elong = mom
    for a in (mask, origin, pts):
        a.setflags(write=False)
    centroid = c + origin
    centroid.setflags(write=False)
    return ShapeTemplate(mask, origin, centroid, area, axis, elong, pts)


def shape_template(image_bgr: np.ndarray, roi, lut: np.ndarray) -> ShapeTemplate | None:
    """The object's silhouette around a teaching box, by the model's light-stable colour.

    The colour (``lut``, :func:`services.vision.colour.light_lut`) is segmented in a
    window of the teaching frame twice the box's size; the region that covers most of
    the box is the object. None when it covers less than half the box (the box holds
    no one object), touches the window's border (it is the background or runs out of
    view), or fills less than :data:`MIN_TEMPLATE_FILL` of the box.

    Returns
    -------
    ShapeTemplate or None
        In the box's (crop's) coordinates.
    """
    x, y, w, h = (int(v) for v in roi)
    hh, ww = image_bgr.shape[:2]
    x0, y0 = max(0, x - w // 2), max(0, y - h // 2)
    x1, y1 = min(ww, x + w + w // 2), min(hh, y + h + h // 2)
    window = image_bgr[y0:y1, x0:x1]
    mask = _top_face((lut[light_bins(window)] >= REGION_LEVEL).astype(np.uint8), window)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    if n <= 1:
        return None
    in_box = labels[y - y0:y - y0 + h, x - x0:x - x0 + w]
    counts = np.bincount(in_box.ravel(), minlength=n)
    counts[0] = 0
    best = int(np.argmax(counts))
    if counts[best] < MIN_TEMPLATE_FILL * w * h:
        return None
    region = (labels == best).astype(np.uint8)
    border = np.concatenate([region[0], region[-1], region[1:-1, 0], region[1:-1, -1]])
    if border.mean() > _WINDOW_BORDER:
        return None
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    outline = cv2.approxPolyDP(outline.astype(np.float32), 0.7, True).reshape(-1, 2)
    return template_from_outline(outline.astype(np.float64) + (x0 - x, y0 - y))


@dataclass(frozen=True)
class RegionCandidate:
    """A region of the model's colour and how the model's silhouette fits it.

    Attributes
    ----------
    similarity : (3, 3) float64
        Model crop pixels -> frame pixels (rotation, scale, translation).
    iou : float
        Overlap of the fitted silhouette with the region.
    scale : float
    angle_deg : float
        Rotation of the model's x axis in the image, [0, 360).
    area_px : float
        The region's area.
    bbox : (x, y, w, h)
    cut : bool
        The region runs out of the image: fitted to the part in view.
    in_view : float
        Share of the object in view (1 when not cut); below :data:`MIN_IN_VIEW` the fit
        is not to be trusted.
    """

    similarity: np.ndarray = field(repr=False)
    iou: float
    scale: float
    angle_deg: float
    area_px: float
    bbox: tuple[int, int, int, int]
    cut: bool = False
    in_view: float = 1.0


def _similarity(t: ShapeTemplate, centre: np.ndarray, angle_deg: float, scale: float
                ) -> np.ndarray:
    a = math.radians(angle_deg)
    r = scale * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    out = np.eye(3)
    out[:2, :2] = r
    out[:2, 2] = centre - r @ t.centroid
    return out


def _iou(t: ShapeTemplate, region: np.ndarray, origin: np.ndarray, sim: np.ndarray, *,
         outside_counts: bool = True) -> float:
    """IoU of the template warped by ``sim`` (into frame pixels) with ``region`` (a 0/1
    mask whose pixel (0, 0) is frame pixel ``origin``). The template's part beyond the
    region's box is missed too, unless ``outside_counts`` is False (the box reaches the
    image border there: that part is out of view)."""
    shift = np.array([[1.0, 0.0, -origin[0]], [0.0, 1.0, -origin[1]], [0.0, 0.0, 1.0]])
    to_crop = np.array([[1.0, 0.0, t.origin[0]], [0.0, 1.0, t.origin[1]], [0.0, 0.0, 1.0]])
    m = (shift @ sim @ to_crop)[:2]
    h, w = region.shape
    warped = cv2.warpAffine(t.mask, m, (w, h), flags=cv2.INTER_NEAREST, borderValue=0)
    inter = int(np.count_nonzero(warped & region))
    union = int(np.count_nonzero(warped | region))
    # the part of the warped template that fell outside the region's box is missed too
    outside = max(0.0, t.area * (sim[0, 0] ** 2 + sim[1, 0] ** 2) - np.count_nonzero(warped)) \
        if outside_counts else 0.0
    return inter / (union + outside) if union else 0.0


def _refine_cut(t: ShapeTemplate, region: np.ndarray, origin: np.ndarray, fit):
    """A region cut by the image border: its centroid and area are biased, so centre,
    angle and scale are hill-climbed on the overlap, the part out of view not counted.
    Returns ``(iou, angle, scale, area, centre, share of the fitted outline in view)``."""
    iou, angle, scale, area, centre = fit
    p = np.array([centre[0], centre[1], angle, math.log(scale)])
    steps = np.array([6.0, 6.0, 3.0, 0.05])

    def score(q):
        return _iou(t, region, origin, _similarity(t, q[:2], q[2], math.exp(q[3])),
                    outside_counts=False)
    best = score(p)
    for _round in range(5):
        improved = True
        while improved:
            improved = False
            for k in range(4):
                for sign in (-1.0, 1.0):
                    q = p.copy()
                    q[k] += sign * steps[k]
                    v = score(q)
                    if v > best:
                        best, p, improved = v, q, True
        steps /= 2
    scale = math.exp(p[3])
    in_view = float(np.count_nonzero(region)) / max(1.0, t.area * scale * scale)
    return best, p[2] % 360.0, scale, area, p[:2], min(1.0, in_view)


def _fit(t: ShapeTemplate, region: np.ndarray, origin: np.ndarray):
    mom = _moments(region)
    if mom is None:
        return None
    c, area, axis, elong = mom
    centre = c + origin
    scale = math.sqrt(area / t.area)
    if elong >= _ELONGATED and t.elongation >= _ELONGATED:
        base = axis - t.axis_deg
        angles = [base, base + 180.0]
        step = 1.0
    else:
        angles = list(np.arange(0.0, 360.0, SWEEP_STEP_DEG))
        step = SWEEP_STEP_DEG / 2
    scored = [(_iou(t, region, origin, _similarity(t, centre, a, scale)), a) for a in angles]
    best_iou, best = max(scored)
    while step >= 0.5:  # hill-climb the angle
        for a in (best - step, best + step):
            v = _iou(t, region, origin, _similarity(t, centre, a, scale))
            if v > best_iou:
                best_iou, best = v, a
        step /= 2
    return best_iou, best % 360.0, scale, area, centre


def find_regions(frame_bgr: np.ndarray, lut: np.ndarray, template: ShapeTemplate, *,
                 gains=None, max_candidates: int = 8) -> list[RegionCandidate]:
    """Regions of the model's colour in a frame, each fitted with the model's silhouette,
    best overlap first.

    Parameters
    ----------
    frame_bgr : (H, W, 3) uint8
    lut : (258,) uint8
        The model's light-stable table.
    template : ShapeTemplate
    gains : (3,) float, optional
        The frame's correction to the teaching light.
    max_candidates : int
        Regions fitted at most (largest first).
    """
    small = cv2.resize(frame_bgr, (frame_bgr.shape[1] // 2, frame_bgr.shape[0] // 2),
                       interpolation=cv2.INTER_AREA)
    mask = (lut[light_bins(small, gains)] >= REGION_LEVEL).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    lo, hi = (template.area * s * s / 4.0 for s in SCALE_RANGE)
    order = sorted(range(1, n), key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    out = []
    hh, ww = frame_bgr.shape[:2]
    for i in order[:max_candidates]:
        if not lo <= stats[i, cv2.CC_STAT_AREA] <= hi:
            continue
        x, y, w, h = (int(v) * 2 for v in stats[i, :4])
        pad = 6
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(ww, x + w + pad), min(hh, y + h + pad)
        box = frame_bgr[y0:y1, x0:x1]
        full = _top_face((lut[light_bins(box, gains)] >= REGION_LEVEL).astype(np.uint8), box)
        full = cv2.morphologyEx(full, cv2.MORPH_OPEN, _OPEN)
        region = _filled_largest(full)
        if region is None:
            continue
        fit = _fit(template, region, np.array([x0, y0], float))
        if fit is None:
            continue
        cut = (x0 == 0 and region[:, 0].any()) or (y0 == 0 and region[0].any()) or \
            (x1 == ww and region[:, -1].any()) or (y1 == hh and region[-1].any())
        if cut:
            # room for the whole template around the region (its rest is out of view)
            grow = int(math.ceil(math.hypot(*template.mask.shape) * 1.3))
            bx0, by0 = max(0, x0 - grow), max(0, y0 - grow)
            bx1, by1 = min(ww, x1 + grow), min(hh, y1 + grow)
            big = np.zeros((by1 - by0, bx1 - bx0), np.uint8)
            big[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0] = region
            *fit, in_view = _refine_cut(template, big, np.array([bx0, by0], float), fit)
            # the share in view, of the fitted outline and of the taught one (a smaller
            # outline inside the part in view fits as well): too little is reported only
            in_view = min(in_view, fit[3] / template.area)
        else:
            in_view = 1.0
        iou, angle, scale, area, centre = fit
        if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
            continue
        sim = _similarity(template, centre, angle, scale)
        sim.setflags(write=False)
        out.append(RegionCandidate(sim, float(iou), float(scale), float(angle), float(area),
                                   (x0, y0, x1 - x0, y1 - y0), bool(cut), float(in_view)))
    out.sort(key=lambda c: -c.iou)
    return out
