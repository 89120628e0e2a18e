"""Identify taught models in a frame: keypoints, k-NN ratio matching, RANSAC homography,
outline checks, then hue–saturation back projection to confirm the colour (paper, III).

The colour score of a candidate is 200 (``TAUGHT_SCORE``) x its mean back projection
inside the outline divided by the model's self-score (its mean back projection over
its own teaching box): 200 means as much agreement with the model as the taught box
had, whatever bin is the model's peak and however loosely the box was drawn
(:func:`services.vision.histogram.colour_model`).

The frame's keypoints, descriptors and H–S bin image are computed once per frame and
shared by every model, so five models cost little more than one: per model there is
only a k-NN match against its (cached) descriptors, a homography per instance and a
table lookup over the outline.

Several instances of one model are all found: after each candidate the inliers (and
every other match inside its outline) are removed and the search runs again, for at
most ``max_instances`` rounds. A colour-rejected candidate is reported and removed
like an accepted one, so a white clip that matches the yellow clip's print better
than the yellow clip itself does not hide it.

References
----------
The paper, section III-A (SURF, k-NN matching) and III-B (back projection).
Hartley, R. and Zisserman, A., *Multiple View Geometry*, 2nd ed., sec. 4.7 (RANSAC
homography) and sec. 2.3 (convex quadrilaterals under homographies that keep the
points on the same side of the line at infinity).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import MappingProxyType

import cv2
import numpy as np

from services.vision.colour import balance_gains, illuminant, light_bins, light_lut, region_mean
from services.vision.features import (
    DetectorSettings,
    Features,
    RatioMatcher,
    detect_features,
)
from services.vision.histogram import (
    TAUGHT_SCORE,
    back_project_bins,
    back_projection_lut,
    hs_bin_index,
)
from services.vision.models import CROP_PAD_PX, Model
from services.vision.region import (
    MIN_IN_VIEW,
    MIN_SHAPE_IOU,
    find_regions,
    template_from_outline,
)
from services.vision.results import Detection, Identification, Rejection, StageTimings

__all__ = ["DEFAULT_DETECTOR", "OutlineLimits", "Identifier", "identify", "outline_problem", "in_plane_angle"]

#: The paper's detector, with settings.vision's default Hessian threshold.
DEFAULT_DETECTOR = DetectorSettings.of("SURF")

# USAC (Raguram et al., "USAC: a universal framework for random sample consensus",
# PAMI 2013): RANSAC with an SPRT test of each hypothesis and local optimisation, with
# the same reprojection threshold as classic RANSAC. On match sets holding no instance
# (every model's last search round, and every absent model's first) OpenCV's classic
# cv2.RANSAC runs all maxIters hypotheses, about 30 ms for 2000; USAC's SPRT drops
# them in well under a millisecond. USAC_FAST (lighter local optimisation) measured
# fastest of the USAC presets on the sim's frames, for the same detections
# (20 models, 8 frames: RANSAC 812, USAC_DEFAULT 33, USAC_ACCURATE 19, USAC_FAST 12 ms
# of homography time per frame on a loaded 2-core machine). Seeded: deterministic.
_ROBUST = cv2.USAC_FAST

_EMPTY2 = np.zeros((0, 2), np.float32)
_EMPTY2.setflags(write=False)
_EMPTYB = np.zeros(0, bool)
_EMPTYB.setflags(write=False)


@dataclass(frozen=True)
class OutlineLimits:
    """Sanity limits on a projected model outline.

    Attributes
    ----------
    min_area_px : float
        Smallest outline area, px^2 (a degenerate homography squeezes it).
    min_scale, max_scale : float
        Plausible linear scale of the outline relative to the crop (area ratio is the
        square).
    max_side_ratio : float
        Largest ratio between opposite sides (strong foreshortening is implausible for
        a camera looking down at a table).
    """

    min_area_px: float = 100.0
    min_scale: float = 0.2
    max_scale: float = 5.0
    max_side_ratio: float = 3.0


def _crop_corners(w: int, h: int) -> np.ndarray:
    # Pixel edges of the crop (pixel centres are at integer coordinates).
    return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])


def _shoelace(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def outline_problem(corners: np.ndarray, model_size: tuple[int, int], *,
                    limits: OutlineLimits = OutlineLimits()) -> str | None:
    """Why a projected outline is implausible, or None if it passes.

    Parameters
    ----------
    corners : (4, 2) float
        The crop's corners projected into the frame, in crop order (TL, TR, BR, BL).
    model_size : (w, h)
        Crop size, pixels.
    limits : OutlineLimits, keyword-only

    Returns
    -------
    str or None
        A short reason ("not convex", "mirrored", "area 40 px^2 < 100" ...).
    """
    c = np.asarray(corners, dtype=float)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        return "outline not finite"
    edges = np.roll(c, -1, axis=0) - c
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    # The crop's corners run clockwise on screen (y down): positive cross products.
    if np.all(cross < 0):
        return "mirrored"
    if not np.all(cross > 0):
        return "not convex"
    area = _shoelace(c)
    if area < limits.min_area_px:
        return f"area {area:.0f} px^2 < {limits.min_area_px:.0f}"
    ratio = area / float(model_size[0] * model_size[1])
    if not limits.min_scale ** 2 <= ratio <= limits.max_scale ** 2:
        return f"scale {math.sqrt(ratio):.2f} outside [{limits.min_scale}, {limits.max_scale}]"
    sides = np.linalg.norm(edges, axis=1)
    for a, b in ((0, 2), (1, 3)):
        lo, hi = sorted((sides[a], sides[b]))
        if lo <= 0 or hi / lo > limits.max_side_ratio:
            return f"opposite sides {hi:.0f} / {lo:.0f} px > {limits.max_side_ratio}"
    return None


def in_plane_angle(homography: np.ndarray, point: np.ndarray) -> float:
    """Direction in the image of the model's x axis at a model point, degrees [0, 360).

    The homography's Jacobian at ``point`` maps the model's unit x vector to an image
    vector; its angle is measured from the image x axis towards the image y axis
    (clockwise on screen, as image y points down).

    Parameters
    ----------
    homography : (3, 3) float
        Model pixels -> image pixels.
    point : (2,) float
        Model-crop pixel at which to take the direction (the crop centre).
    """
    h = np.asarray(homography, dtype=float)
    x, y = float(point[0]), float(point[1])
    u = h @ np.array([x, y, 1.0])
    # d(u_xy / u_z)/dx = (h[:2, 0] u_z - u_xy h[2, 0]) / u_z^2
    d = (h[:2, 0] * u[2] - u[:2] * h[2, 0]) / (u[2] * u[2])
    return math.degrees(math.atan2(d[1], d[0])) % 360.0


class _ModelEntry:
    """A model's per-detector cache: crop keypoints, matcher, back-projection table."""

    def __init__(self, model: Model, detector) -> None:
        self.model = model
        self.features = detect_features(model.crop, detector, pad=CROP_PAD_PX)
        self.matcher = RatioMatcher(self.features.descriptors, norm=_norm_of(self.features))
        self.lut = back_projection_lut(model.histogram)
        # colour score = TAUGHT_SCORE x mean back projection / the model's own over its crop
        self.colour_scale = TAUGHT_SCORE / model.colour_self_score
        # the light-stable check (services.vision.colour), for models that have one
        self.light_lut = None if model.light_histogram is None \
            else light_lut(model.light_histogram)
        self.light_scale = None if model.light_self_score is None \
            else TAUGHT_SCORE / model.light_self_score
        self.template = template_from_outline(model.outline_px) \
            if model.method == "shape" else None
        h, w = model.crop.shape[:2]
        self.size = (w, h)
        self.corners = _crop_corners(w, h)
        # the object's centre in the crop: from its edges at teaching, else the crop's
        self.centre = (np.array(model.centre_px, dtype=np.float64)
                       if model.centre_px is not None
                       else np.array([(w - 1) / 2.0, (h - 1) / 2.0]))


def _norm_of(f: Features) -> int:
    return cv2.NORM_HAMMING if f.descriptors.dtype == np.uint8 else cv2.NORM_L2


class Identifier:
    """Identifies a set of models in frames, with one detector.

    Parameters
    ----------
    models : sequence of Model
        Names must be unique.
    detector : DetectorSettings, keyword-only
        Used for the frames and for the models' crops alike (a model taught with
        another detector is described again with this one).
    max_instances : int, keyword-only
        Search rounds per model and frame (each round finds at most one instance).
    ransac_px : float, keyword-only
        RANSAC reprojection threshold, pixels.
    limits : OutlineLimits, keyword-only
    check_colour : bool, keyword-only
        False skips the back-projection test (geometry alone decides; for comparison
        with the paper's "SURF only" step).

    Notes
    -----
    Not thread-safe: use one per worker thread.
    """

    def __init__(self, models=(), *, detector: DetectorSettings = DEFAULT_DETECTOR,
                 max_instances: int = 4, ransac_px: float = 5.0,
                 limits: OutlineLimits = OutlineLimits(), check_colour: bool = True) -> None:
        if not isinstance(detector, DetectorSettings):
            raise TypeError(f"detector must be DetectorSettings, got {type(detector).__name__}")
        if int(max_instances) < 1:
            raise ValueError(f"max_instances must be >= 1, got {max_instances!r}")
        if not (math.isfinite(ransac_px) and ransac_px > 0):
            raise ValueError(f"ransac_px must be > 0, got {ransac_px!r}")
        self.detector_settings = detector
        self._detector = detector.create()
        self.max_instances = int(max_instances)
        self.ransac_px = float(ransac_px)
        self.limits = limits
        self.check_colour = bool(check_colour)
        self._entries: dict[str, _ModelEntry] = {}
        self.set_models(models)

    @property
    def models(self) -> tuple[Model, ...]:
        return tuple(e.model for e in self._entries.values())

    def set_models(self, models) -> None:
        """Replace the model set; crops already described are not described again."""
        names = [m.name for m in models]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"model names must be unique, repeated: {sorted(dup)}")
        old = {id(e.model): e for e in self._entries.values()}
        self._entries = {m.name: old.get(id(m)) or _ModelEntry(m, self._detector)
                         for m in models}

    def model_features(self, name: str) -> Features:
        """Keypoints of a model's crop under this detector (for overlays)."""
        return self._entries[name].features

    def identify(self, frame: np.ndarray, *, names=None,
                 back_projections: bool = False) -> Identification:
        """Find the models in a frame.

        Parameters
        ----------
        frame : (H, W, 3) uint8
            BGR frame (not modified).
        names : iterable of str, optional
            Only these models (all when omitted).
        back_projections : bool, keyword-only
            Also return each model's full back-projection image (for the heat-map
            overlay; costs about a millisecond per model).

        Returns
        -------
        Identification
        """
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 \
                or frame.shape[2] != 3 or 0 in frame.shape:
            raise ValueError(f"frame must be (H, W, 3) uint8 BGR, got "
                             f"{getattr(frame, 'shape', type(frame).__name__)} "
                             f"{getattr(frame, 'dtype', '')}")
        if names is None:
            entries = list(self._entries.values())
        else:
            names = list(names)
            unknown = [n for n in names if n not in self._entries]
            if unknown:
                raise KeyError(f"unknown models {unknown}; have {sorted(self._entries)}")
            entries = [self._entries[n] for n in names]

        t0 = time.perf_counter()
        feats = detect_features(frame, self._detector)
        detect_ms = (time.perf_counter() - t0) * 1e3
        frame_ctx = _Frame(frame, feats)

        detections: list[Detection] = []
        tot = {"match": 0.0, "homography": 0.0, "colour": 0.0}
        for e in entries:
            dets, t = self._identify_model(e, frame_ctx, detect_ms)
            detections.extend(dets)
            for k in tot:
                tot[k] += t[k]
        bps = {}
        if back_projections:
            t0 = time.perf_counter()
            bins = frame_ctx.bins()
            for e in entries:
                img = back_project_bins(bins, e.lut)
                img.setflags(write=False)
                bps[e.model.name] = img
            tot["colour"] += (time.perf_counter() - t0) * 1e3
        tot["colour"] += frame_ctx.bins_ms
        return Identification(tuple(detections), feats, frame.shape[:2],
                              self.detector_settings.name,
                              StageTimings(detect_ms, tot["match"], tot["homography"],
                                           tot["colour"]),
                              MappingProxyType(bps))

    # -- one model -----------------------------------------------------------------------
    def _colour(self, e: _ModelEntry, fr: _Frame, corners: np.ndarray) -> float | None:
        if not self.check_colour:
            return None
        if e.light_lut is not None:
            return fr.light_score(e.light_lut, corners, e.model.reference_bgr) * e.light_scale
        return fr.colour_score(e.lut, corners) * e.colour_scale

    def _identify_shape(self, e: _ModelEntry, fr: _Frame, detect_ms: float):
        """The texture-poor method (services.vision.region): colour regions fitted with
        the model's silhouette, then the same colour gate."""
        thr = e.model.thresholds
        t0 = time.perf_counter()
        out: list[Detection] = []
        col_total = 0.0
        cands = [] if e.template is None else find_regions(
            fr.frame, e.light_lut, e.template, gains=fr.gains_for(e.model.reference_bgr),
            max_candidates=2 * self.max_instances + 2)
        shape_ms = (time.perf_counter() - t0) * 1e3

        def make(instance, reason, detail, *, hom=None, corners=None, centre=None, angle=None,
                 score=None, iou=None, col_ms=0.0):
            for a in (hom, corners, centre):
                if a is not None:
                    a.setflags(write=False)
            return Detection(e.model.name, reason, detail, instance, 0, 0, 0.0, score, corners,
                             centre, angle, hom, _EMPTY2, _EMPTY2, _EMPTYB,
                             StageTimings(detect_ms, 0.0, shape_ms if instance == 0 else 0.0,
                                          col_ms), method="shape", shape_score=iou)

        if not cands:
            out.append(make(0, Rejection.NO_REGION,
                            "no region of the model's colour and size in the frame"))
        accepted = 0
        for k, c in enumerate(cands):
            if accepted >= self.max_instances:
                break
            hom = np.array(c.similarity, dtype=np.float64)
            corners = cv2.perspectiveTransform(e.corners.reshape(1, 4, 2), hom).reshape(4, 2)
            centre = cv2.perspectiveTransform(e.centre.reshape(1, 1, 2), hom).reshape(2)
            angle = in_plane_angle(hom, e.centre)
            geo = dict(hom=hom, corners=corners, centre=centre, angle=angle, iou=c.iou)
            if c.in_view < MIN_IN_VIEW:
                out.append(make(k, Rejection.WRONG_SHAPE,
                                f"cut by the image border: about {100 * c.in_view:.0f} % in "
                                f"view < {100 * MIN_IN_VIEW:.0f} %, too little to fit its "
                                "outline", iou=c.iou))
                continue
            if c.iou < MIN_SHAPE_IOU:
                out.append(make(k, Rejection.WRONG_SHAPE,
                                f"outline overlap {c.iou:.2f} < {MIN_SHAPE_IOU} (scale "
                                f"{c.scale:.2f})", **geo))
                continue
            t2 = time.perf_counter()
            score = self._colour(e, fr, corners)
            col_ms = (time.perf_counter() - t2) * 1e3
            col_total += col_ms
            shape = f"outline overlap {c.iou:.2f} >= {MIN_SHAPE_IOU}, scale {c.scale:.2f}" + (
                " (cut by the image border: fitted to the part in view)" if c.cut else "")
            if score is not None and score < thr.min_colour_score:
                out.append(make(k, Rejection.WRONG_COLOUR,
                                f"colour {score:.0f} < {thr.min_colour_score:.0f} ({shape})",
                                score=score, col_ms=col_ms, **geo))
                continue
            accepted += 1
            out.append(make(k, None, shape + ("" if score is None else
                                              f", colour {score:.0f} >= "
                                              f"{thr.min_colour_score:.0f}"),
                            score=score, col_ms=col_ms, **geo))
        out.sort(key=lambda d: (not d.accepted, -(d.shape_score or 0.0)))
        return out, {"match": 0.0, "homography": shape_ms, "colour": col_total}

    def _identify_model(self, e: _ModelEntry, fr: _Frame, detect_ms: float):
        if e.model.method == "shape":
            return self._identify_shape(e, fr, detect_ms)
        thr = e.model.thresholds
        t0 = time.perf_counter()
        pairs = e.matcher.match(fr.features.descriptors, ratio=thr.ratio) \
            if len(fr.features) else np.zeros((0, 2), np.int32)
        match_ms = (time.perf_counter() - t0) * 1e3
        frame_pts = fr.features.points[pairs[:, 0]] if len(pairs) else _EMPTY2
        model_pts = e.features.points[pairs[:, 1]] if len(pairs) else _EMPTY2
        keep = np.ones(len(pairs), bool)
        out: list[Detection] = []
        hom_total = col_total = 0.0
        need = max(4, thr.min_inliers)

        def make(instance, reason, detail, mp, fp, mask, *, inliers=0, hom=None, corners=None,
                 centre=None, angle=None, score=None, hom_ms=0.0, col_ms=0.0):
            n = len(mp)
            for a in (mp, fp, mask):
                a.setflags(write=False)
            for a in (hom, corners, centre):
                if a is not None:
                    a.setflags(write=False)
            return Detection(e.model.name, reason, detail, instance, n, int(inliers),
                             inliers / n if n else 0.0, score, corners, centre, angle, hom,
                             mp, fp, mask, StageTimings(detect_ms, match_ms, hom_ms, col_ms))

        for instance in range(self.max_instances):
            mp, fp = model_pts[keep].copy(), frame_pts[keep].copy()
            n = len(mp)
            if n < need:
                if not out:
                    out.append(make(instance, Rejection.TOO_FEW_MATCHES,
                                    f"{n} matches < {need} needed", mp, fp, np.zeros(n, bool)))
                break
            t1 = time.perf_counter()
            hom, mask = cv2.findHomography(mp, fp, _ROBUST, self.ransac_px,
                                           maxIters=2000, confidence=0.995)
            if hom is None or mask is None or not np.all(np.isfinite(hom)):
                hom_ms = (time.perf_counter() - t1) * 1e3
                hom_total += hom_ms
                if not out:
                    out.append(make(instance, Rejection.BAD_HOMOGRAPHY,
                                    f"no homography from {n} matches", mp, fp,
                                    np.zeros(n, bool), hom_ms=hom_ms))
                break
            inl = mask.ravel().astype(bool)
            n_in = int(inl.sum())
            corners = cv2.perspectiveTransform(e.corners.reshape(1, 4, 2), hom).reshape(4, 2)
            centre = cv2.perspectiveTransform(e.centre.reshape(1, 1, 2), hom).reshape(2)
            problem = outline_problem(corners, e.size, limits=self.limits)
            angle = in_plane_angle(hom, e.centre) if problem is None else None
            hom_ms = (time.perf_counter() - t1) * 1e3
            hom_total += hom_ms
            geo = dict(inliers=n_in, hom=hom, corners=corners, centre=centre, angle=angle,
                       hom_ms=hom_ms)
            if n_in < thr.min_inliers:
                if not out:
                    out.append(make(instance, Rejection.TOO_FEW_MATCHES,
                                    f"{n_in} inliers < {thr.min_inliers} (of {n} matches)",
                                    mp, fp, inl, **geo))
                break
            idx = np.flatnonzero(keep)
            if problem is not None:
                out.append(make(instance, Rejection.BAD_HOMOGRAPHY,
                                f"{problem} ({n_in} inliers)", mp, fp, inl, **geo))
                keep[idx[inl]] = False
                continue
            t2 = time.perf_counter()
            score = self._colour(e, fr, corners)
            col_ms = (time.perf_counter() - t2) * 1e3
            col_total += col_ms
            if score is not None and score < thr.min_colour_score:
                reason = Rejection.WRONG_COLOUR
                detail = (f"colour {score:.0f} < {thr.min_colour_score:.0f} "
                          f"({n_in} inliers)")
            else:
                reason = None
                detail = f"{n_in} inliers >= {thr.min_inliers}" + (
                    "" if score is None else
                    f", colour {score:.0f} >= {thr.min_colour_score:.0f}")
            out.append(make(instance, reason, detail, mp, fp, inl, score=score,
                            col_ms=col_ms, **geo))
            # Remove this instance: its inliers and any other match inside its outline.
            inside = _inside_convex(frame_pts[idx], corners)
            keep[idx[inl | inside]] = False
        return out, {"match": match_ms, "homography": hom_total, "colour": col_total}


def _inside_convex(points: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """(N,) bool: which points lie inside a clockwise (on screen) convex quadrilateral."""
    if len(points) == 0:
        return np.zeros(0, bool)
    p = np.asarray(points, dtype=float)
    inside = np.ones(len(p), bool)
    for k in range(4):
        a, b = quad[k], quad[(k + 1) % 4]
        inside &= (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0]) >= 0
    return inside


class _Frame:
    """Per-frame shared state. The full H–S bin image is made only when asked for (the
    back-projection overlay); a colour score needs only the bins of its outline's box."""

    def __init__(self, frame: np.ndarray, features: Features) -> None:
        self.frame = frame
        self.features = features
        self._bins: np.ndarray | None = None
        self.bins_ms = 0.0
        self._light: np.ndarray | None = None
        self._light_done = False

    def gains_for(self, reference) -> np.ndarray:
        """Per-channel correction of this frame to a model's teaching light."""
        if reference is None:
            return np.ones(3)
        if not self._light_done:
            self._light, self._light_done = illuminant(self.frame), True
        return balance_gains(reference, self._light)

    def light_score(self, lut: np.ndarray, corners: np.ndarray, reference) -> float:
        """Mean light-stable back projection (0-255) over the outline's counted pixels
        (services.vision.colour); the caller divides it by the model's self-score."""
        box = self._outline_box(corners)
        if box is None:
            return 0.0
        (x0, y0, x1, y1), sel = box
        bins = light_bins(self.frame[y0:y1, x0:x1], self.gains_for(reference))
        return region_mean(bins, lut, sel)[0]

    def _outline_box(self, corners: np.ndarray):
        h, w = self.frame.shape[:2]
        x0, y0 = np.floor(corners.min(0)).astype(int)
        x1, y1 = np.ceil(corners.max(0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return None
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        pts = np.round((corners - (x0, y0)) * 16).astype(np.int32)
        cv2.fillConvexPoly(mask, pts, 1, cv2.LINE_8, shift=4)
        sel = mask.astype(bool)
        return ((x0, y0, x1, y1), sel) if sel.any() else None

    def bins(self) -> np.ndarray:
        if self._bins is None:
            t0 = time.perf_counter()
            self._bins = hs_bin_index(self.frame)
            self.bins_ms = (time.perf_counter() - t0) * 1e3
        return self._bins

    def colour_score(self, lut: np.ndarray, corners: np.ndarray) -> float:
        """Mean back projection (0–255) over the outline's pixels that lie in the frame.

        The caller divides it by the model's self-score (see
        :func:`services.vision.histogram.colour_model`)."""
        outline = self._outline_box(corners)
        if outline is None:
            return 0.0
        (x0, y0, x1, y1), sel = outline
        box = self._bins[y0:y1, x0:x1] if self._bins is not None else \
            hs_bin_index(self.frame[y0:y1, x0:x1])
        values = back_project_bins(box, lut)
        return float(values[sel].mean())


def identify(frame: np.ndarray, models, *, detector: DetectorSettings = DEFAULT_DETECTOR,
             back_projections: bool = False, **options) -> Identification:
    """One-shot identification (builds an :class:`Identifier`; reuse one for a stream).

    Parameters
    ----------
    frame : (H, W, 3) uint8
        BGR.
    models : sequence of Model
    detector : DetectorSettings, keyword-only
    back_projections : bool, keyword-only
    **options
        ``max_instances``, ``ransac_px``, ``limits``, ``check_colour`` of
        :class:`Identifier`.
    """
    return Identifier(models, detector=detector, **options).identify(
        frame, back_projections=back_projections)
