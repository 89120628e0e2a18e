"""Taught object models and the library that stores them.

A :class:`Model` is what the operator taught: the crop (kept as a PNG), the region of
interest it was cut from, the name, the creation time, the detector settings, the
16 x 16 hue–saturation histogram of the object with the background around the box
taken out (paper, III-B; :func:`services.vision.histogram.colour_model`), its
colour self-score, per-model thresholds and the grip force the pick sequence uses.

Models of the third format (``"gripsight-model/3"``) add the light-stable colour
(:mod:`services.vision.colour`: the 257-bin histogram with its achromatic bin and the
teaching frame's light) and the identification method (``"features"``, or ``"shape"``
for a texture-poor object: :mod:`services.vision.region`). A model of the second (or
first) format has neither: it is identified by features and its colour is checked the
paper's way, as before; re-teaching it gives it the light-stable check.

Models written by the first version (``"format": "gripsight-model/1"``) have no
colour section: their histogram is the whole box's (no background was taken out)
and their self-score is derived from the stored crop when they are loaded;
:attr:`Model.background_share` is None for them.

The :class:`ModelLibrary` keeps one folder per model under a root (by default
``services.paths.library_dir()``)::

    <root>/yellow_clip/model.json   human-readable metadata (the name is authoritative)
    <root>/yellow_clip/crop.png     the crop, BGR as taught

A new model folder is written in full under a hidden temporary name, then renamed
into place, so a reader never sees half a model; metadata edits replace
``model.json`` atomically (temporary file, then rename).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import re
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from services.vision.colour import (
    N_BINS,
    LightColour,
    light_bins,
    light_colour_model,
    light_lut,
    region_mean,
)
from services.vision.features import (
    DetectorError,
    DetectorSettings,
    Features,
    detect_features,
)
from services.vision.histogram import (
    HUE_BINS,
    SAT_BINS,
    TAUGHT_SCORE,
    ColourModel,
    HistogramError,
    back_projection_lut,
    colour_model,
    histogram_image,
    hs_bin_index,
    mean_back_projection,
)
from services.vision.region import ShapeTemplate, shape_template, template_from_outline
from services.vision.shape import ObjectAxis, object_axis

__all__ = [
    "VisionInputError",
    "ImageReadError",
    "RoiError",
    "TooFewKeypointsError",
    "ModelNameError",
    "ModelFileError",
    "ModelNotFoundError",
    "ModelExistsError",
    "Thresholds",
    "Model",
    "TeachPreview",
    "ModelLibrary",
    "read_image",
    "check_roi",
    "teach_preview",
    "teach",
    "model_from_preview",
    "METHODS",
    "KEYPOINTS_PER_INLIER",
    "CROP_PAD_PX",
    "MIN_OBJECT_SHARE_WARN",
]

FORMAT = "gripsight-model/3"
#: The second format: the paper's colour check only, always identified by features.
FORMAT_V2 = "gripsight-model/2"
#: Identification methods: keypoints + homography, or colour region + outline shape.
METHODS = ("features", "shape")
#: The first format: no colour section (histogram of the whole box, no self-score).
FORMAT_V1 = "gripsight-model/1"
META_FILE = "model.json"
CROP_FILE = "crop.png"
# A crop must offer this many keypoints per required inlier: RANSAC keeps only a part
# of the matches (occlusion, perspective, the ratio test), so 2x is the floor.
KEYPOINTS_PER_INLIER = 2
# Crops are described padded (see features.detect_features), at teaching and later.
CROP_PAD_PX = 32


class VisionInputError(ValueError):
    """Bad input to teaching or identification; the message names what arrived."""


class ImageReadError(VisionInputError):
    """An image file that is missing or cannot be decoded."""


class RoiError(VisionInputError):
    """A region of interest that is empty or not inside the image."""


class TooFewKeypointsError(VisionInputError):
    """A crop with too few keypoints to be identified later."""


class ModelNameError(VisionInputError):
    """A model name that is empty or unsafe."""


class ModelFileError(VisionInputError):
    """A model folder whose files are missing or corrupt."""


class ModelNotFoundError(VisionInputError, KeyError):
    """No model of that name in the library."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ModelExistsError(VisionInputError):
    """A model of that name is already in the library."""


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 BGR.

    Raises
    ------
    ImageReadError
        If the file is missing or not an image OpenCV can decode.
    """
    p = Path(path)
    if not p.is_file():
        raise ImageReadError(f"image file {str(p)!r} does not exist")
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ImageReadError(f"{str(p)!r} is not an image that can be read")
    return img


def check_name(name: Any) -> str:
    """A model name: 1–64 printable characters, no path separators, not starting with '.'."""
    if not isinstance(name, str) or not name.strip():
        raise ModelNameError(f"a model name must be a non-empty string, got {name!r}")
    name = name.strip()
    if len(name) > 64 or name.startswith(".") or re.search(r"[/\\\x00-\x1f\x7f]", name):
        raise ModelNameError(f"model name {name!r} must be at most 64 printable characters, "
                             "without '/' or '\\', not starting with '.'")
    return name


def check_roi(roi: Any, image_shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """Validate an ROI ``(x, y, w, h)`` in pixels against an image of ``image_shape``.

    Raises
    ------
    RoiError
        If it is not four integers, is empty (w or h <= 0) or is not wholly inside.
    """
    try:
        vals = [float(v) for v in roi]
    except (TypeError, ValueError):
        raise RoiError(f"ROI must be four numbers x, y, w, h; got {roi!r}") from None
    if len(vals) != 4 or not all(math.isfinite(v) and v.is_integer() for v in vals):
        raise RoiError(f"ROI must be four integers x, y, w, h; got {roi!r}")
    x, y, w, h = (int(v) for v in vals)
    if w <= 0 or h <= 0:
        raise RoiError(f"ROI {x},{y},{w},{h} is empty (width and height must be > 0)")
    ih, iw = image_shape[:2]
    if x < 0 or y < 0 or x + w > iw or y + h > ih:
        raise RoiError(f"ROI {x},{y},{w},{h} is not inside the {iw}x{ih} image")
    return x, y, w, h


@dataclass(frozen=True)
class Thresholds:
    """Per-model acceptance thresholds (defaults: ``settings.vision``).

    Attributes
    ----------
    min_inliers : int
        Fewest RANSAC inliers, >= 4.
    min_colour_score : float
        Lowest colour score, 0–255: 200 x the mean back projection inside the outline /
        the model's self-score (200 = as much colour agreement as the taught box had
        with its own model; :data:`services.vision.histogram.TAUGHT_SCORE`).
    ratio : float
        Lowe's ratio for the k-NN matches, (0, 1).
    """

    min_inliers: int = 12
    min_colour_score: float = 120.0
    ratio: float = 0.75

    def __post_init__(self) -> None:
        if isinstance(self.min_inliers, bool) or int(self.min_inliers) != self.min_inliers \
                or self.min_inliers < 4:
            raise VisionInputError(f"min_inliers must be an integer >= 4, got {self.min_inliers!r}")
        if not (math.isfinite(self.min_colour_score) and 0 <= self.min_colour_score <= 255):
            raise VisionInputError(f"min_colour_score must be in [0, 255], got "
                                   f"{self.min_colour_score!r}")
        if not (math.isfinite(self.ratio) and 0 < self.ratio < 1):
            raise VisionInputError(f"ratio must be in (0, 1), got {self.ratio!r}")
        object.__setattr__(self, "min_inliers", int(self.min_inliers))
        object.__setattr__(self, "min_colour_score", float(self.min_colour_score))
        object.__setattr__(self, "ratio", float(self.ratio))

    @classmethod
    def from_settings(cls, vision) -> Thresholds:
        """From a :class:`services.settings.VisionSettings`."""
        return cls(vision.min_inliers, vision.min_colour_score, vision.ratio)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Model:
    """A taught object. Compared by identity (it holds arrays); edit with
    :func:`dataclasses.replace` and save with :meth:`ModelLibrary.save`.

    Attributes
    ----------
    name : str
    crop : (h, w, 3) uint8
        BGR crop, read-only.
    roi : (x, y, w, h)
        Where the crop was cut from, pixels of the teaching image.
    created : str
        ISO 8601 UTC time of teaching.
    detector : DetectorSettings
        The detector the model was taught with.
    histogram : (16, 16) float64
        Hue–saturation probabilities of the object (sum 1), read-only: the crop's with
        the background around the box taken out (the whole crop's for a model taught
        by the first version, or when the object has its surroundings' colours).
    n_keypoints : int
        Keypoints the detector found on the crop at teaching.
    thresholds : Thresholds
    grip_force_n : float
        Grip force for this object, newtons.
    background_share : float or None
        Share of the crop's pixels estimated to be background at teaching, [0, 1], and
        taken out of ``histogram``; None when no background was taken out (a
        first-version model, no room for a ring around the box, or an object with its
        surroundings' colours).
    short_axis_deg : float or None
        Direction of the object's short side in crop coordinates (x right, y down),
        degrees in [0, 180), from its silhouette in the teaching frame
        (:func:`services.vision.shape.object_axis`); the grasp closes across it. None
        when the silhouette did not give one (a model taught before it was measured,
        a square-ish object, no ring around the box): the box's short side is used.
    centre_px : (float, float) or None
        The object's centre in crop coordinates, from its edges in the teaching frame
        (:attr:`services.vision.shape.ObjectAxis.centre_px`): the point identification
        reports as the object's centre, so a box drawn off-centre around the object does
        not move it. None (the crop's centre is used) when the silhouette gave no axis.
    light_histogram : (257,) float64 or None
        The light-stable colour (:mod:`services.vision.colour`), read-only; None for a
        model of the second format (its colour is checked the paper's way).
    reference_bgr : (float, float, float) or None
        The teaching frame's light (B, G, R), frames are corrected to; None when it
        could not be estimated (or a second-format model).
    method : {"features", "shape"}
        How the model is identified: keypoints + homography, or (a texture-poor object)
        its colour region and outline shape.
    outline_px : (N, 2) float64 or None
        The object's outline in crop pixels (it may reach past the crop), found by its
        light-stable colour at teaching; required by the shape method.
    colour_self_score : float
        Derived, not passed: the mean back projection of ``histogram`` over the crop,
        0–255; a region's colour score is ``TAUGHT_SCORE`` (200) x its mean back
        projection / this.
    light_self_score : float or None
        Derived: the same for ``light_histogram`` (None without one).
    """

    name: str
    crop: np.ndarray = field(repr=False)
    roi: tuple[int, int, int, int]
    created: str
    detector: DetectorSettings
    histogram: np.ndarray = field(repr=False)
    n_keypoints: int
    thresholds: Thresholds = field(default_factory=Thresholds)
    grip_force_n: float = 8.0
    background_share: float | None = None
    short_axis_deg: float | None = None
    centre_px: tuple[float, float] | None = None
    light_histogram: np.ndarray | None = field(default=None, repr=False)
    reference_bgr: tuple[float, float, float] | None = None
    method: str = "features"
    outline_px: np.ndarray | None = field(default=None, repr=False)
    colour_self_score: float = field(init=False, repr=False)
    light_self_score: float | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", check_name(self.name))
        c = np.asarray(self.crop)
        if c.dtype != np.uint8 or c.ndim != 3 or c.shape[2] != 3 or 0 in c.shape:
            raise VisionInputError(f"crop must be (h, w, 3) uint8, got {c.shape} {c.dtype}")
        h = np.asarray(self.histogram, dtype=np.float64)
        if h.shape != (HUE_BINS, SAT_BINS) or not np.all(np.isfinite(h)) or np.any(h < 0) \
                or h.sum() <= 0:
            raise VisionInputError(f"histogram must be a ({HUE_BINS}, {SAT_BINS}) array of "
                                   f"non-negative numbers, not all zero; got shape {h.shape}")
        if not (math.isfinite(self.grip_force_n) and self.grip_force_n > 0):
            raise VisionInputError(f"grip_force_n must be a positive number, got "
                                   f"{self.grip_force_n!r}")
        bs = self.background_share
        if bs is not None and (isinstance(bs, bool) or not isinstance(bs, (int, float))
                               or not math.isfinite(bs) or not 0 <= bs <= 1):
            raise VisionInputError(f"background_share must be in [0, 1] or None, got {bs!r}")
        object.__setattr__(self, "crop", _readonly(c))
        object.__setattr__(self, "histogram", _readonly(h / h.sum()))
        object.__setattr__(self, "roi", tuple(int(v) for v in self.roi))
        object.__setattr__(self, "grip_force_n", float(self.grip_force_n))
        object.__setattr__(self, "background_share", None if bs is None else float(bs))
        ax = self.short_axis_deg
        if ax is not None and (isinstance(ax, bool) or not isinstance(ax, (int, float))
                               or not math.isfinite(ax) or not 0 <= ax < 180):
            raise VisionInputError(f"short_axis_deg must be in [0, 180) or None, got {ax!r}")
        object.__setattr__(self, "short_axis_deg", None if ax is None else float(ax))
        cp = self.centre_px
        if cp is not None:
            try:
                cx, cy = (float(v) for v in cp)
            except (TypeError, ValueError):
                raise VisionInputError(f"centre_px must be two numbers (x, y) or None, "
                                       f"got {cp!r}") from None
            ch, cw = c.shape[:2]
            if not (math.isfinite(cx) and math.isfinite(cy) and 0 <= cx <= cw - 1
                    and 0 <= cy <= ch - 1):
                raise VisionInputError(f"centre_px must lie in the {cw}x{ch} crop, got {cp!r}")
            object.__setattr__(self, "centre_px", (cx, cy))
        # Derived from the crop, so a first-version model (no stored self-score) gets
        # the same as one taught now from the same crop and histogram.
        self_score = mean_back_projection(hs_bin_index(self.crop),
                                          back_projection_lut(self.histogram))
        if self_score <= 0:
            raise VisionInputError(
                f"the histogram of model {self.name!r} gives its own crop a mean back "
                "projection of 0 (none of the crop's colours is in it), so no colour "
                "score can be normalised by it; re-teach the model")
        object.__setattr__(self, "colour_self_score", self_score)
        if self.method not in METHODS:
            raise VisionInputError(f"method must be one of {METHODS}, got {self.method!r}")
        light_self = None
        if self.light_histogram is not None:
            lh = np.asarray(self.light_histogram, dtype=np.float64).reshape(-1)
            if lh.shape != (N_BINS,) or not np.all(np.isfinite(lh)) or np.any(lh < 0) \
                    or lh.sum() <= 0:
                raise VisionInputError(f"light_histogram must be {N_BINS} non-negative "
                                       f"numbers, not all zero; got shape {lh.shape}")
            object.__setattr__(self, "light_histogram", _readonly(lh / lh.sum()))
            light_self = region_mean(light_bins(self.crop), light_lut(lh))[0]
            if light_self <= 0:
                raise VisionInputError(f"the light-stable colour of model {self.name!r} "
                                       "scores 0 on its own crop; re-teach the model")
        elif self.method != "features":
            raise VisionInputError(f"model {self.name!r}: method {self.method!r} needs a "
                                   "light-stable colour (light_histogram)")
        if self.outline_px is not None:
            if template_from_outline(self.outline_px) is None:
                raise VisionInputError(f"outline_px of model {self.name!r} is not a polygon "
                                       "of at least 3 finite points")
            object.__setattr__(self, "outline_px",
                               _readonly(np.asarray(self.outline_px, np.float64).reshape(-1, 2)))
        elif self.method == "shape":
            raise VisionInputError(f"model {self.name!r}: the shape method needs outline_px")
        ref = self.reference_bgr
        if ref is not None:
            try:
                ref = tuple(float(v) for v in ref)
            except (TypeError, ValueError):
                raise VisionInputError(f"reference_bgr must be three numbers or None, got "
                                       f"{ref!r}") from None
            if len(ref) != 3 or not all(math.isfinite(v) and 0 < v <= 255 for v in ref):
                raise VisionInputError(f"reference_bgr must be three levels in (0, 255], "
                                       f"got {self.reference_bgr!r}")
            object.__setattr__(self, "reference_bgr", ref)
        object.__setattr__(self, "light_self_score", light_self)

    def metadata(self) -> dict[str, Any]:
        """The JSON metadata written to ``model.json``."""
        return {
            "format": FORMAT,
            "name": self.name,
            "created": self.created,
            "roi": list(self.roi),
            "crop": {"file": CROP_FILE, "width": int(self.crop.shape[1]),
                     "height": int(self.crop.shape[0])},
            "detector": self.detector.as_dict(),
            "keypoints": int(self.n_keypoints),
            "thresholds": dataclasses.asdict(self.thresholds),
            "grip_force_n": self.grip_force_n,
            "histogram": {"hue_bins": HUE_BINS, "hue_range": [0, 180], "sat_bins": SAT_BINS,
                          "sat_range": [0, 256], "rows": "hue", "columns": "saturation",
                          "values": [[round(float(v), 6) for v in row]
                                     for row in self.histogram]},
            "colour": {
                "background_share": None if self.background_share is None
                else round(self.background_share, 4),
                "background_removed": self.background_share is not None,
                # derived again from the crop when read; written for the reader's sake
                "self_score": round(self.colour_self_score, 3),
                "score": f"{TAUGHT_SCORE:.0f} x mean back projection in the outline / "
                         "self_score",
            },
            "method": self.method,
            "light_colour": None if self.light_histogram is None else {
                "bins": "256 hue-saturation bins (hue_bin * 16 + saturation_bin), then "
                        "the achromatic bin",
                "values": [round(float(v), 6) for v in self.light_histogram],
                "reference_bgr": None if self.reference_bgr is None
                else [round(v, 3) for v in self.reference_bgr],
                # derived again from the crop when read; written for the reader's sake
                "self_score": round(float(self.light_self_score), 3),
            },
            "shape": {
                "short_axis_deg": None if self.short_axis_deg is None
                else round(self.short_axis_deg, 3),
                "centre_px": None if self.centre_px is None
                else [round(v, 3) for v in self.centre_px],
                "source": "silhouette" if self.short_axis_deg is not None
                else "teaching box",
                "outline_px": None if self.outline_px is None
                else [[round(float(a), 2), round(float(b), 2)] for a, b in self.outline_px],
                "frame": "crop pixels, x right, y down, degrees in [0, 180)",
            },
        }


#: Below this share of object pixels the teach preview warns that the box is mostly
#: background (the colour is then learnt from few pixels).
MIN_OBJECT_SHARE_WARN = 0.2


@dataclass(frozen=True)
class TeachPreview:
    """What the teach dialog shows before saving.

    Attributes
    ----------
    crop : (h, w, 3) uint8
    roi : (x, y, w, h)
    keypoints : Features
        Keypoints of the crop (crop coordinates).
    colour : ColourModel
        The object's colour model and its self-check (background share, the ring's
        score against it).
    histogram : (16, 16) float64
        ``colour.histogram``: the object's, background taken out.
    histogram_image : (192, 192, 3) uint8
        The histogram drawn by :func:`services.vision.histogram.histogram_image`.
    detector : DetectorSettings
    min_keypoints : int
    min_colour_score : float
        The threshold the model will be saved with.
    axis : ObjectAxis or None
        The object's silhouette rectangle in the crop (its short side is where the
        fingers will close across); None when the box gave none (the box's shorter
        side is used then).
    light : LightColour or None
        The light-stable colour (:mod:`services.vision.colour`) the decision uses.
    template : ShapeTemplate or None
        The object's silhouette by that colour (for the texture-poor method).
    enough_keypoints : bool
        Whether the crop has the keypoints needed to identify it by features.
    method : "features", "shape" or None
        How the model will be identified: by features when it has enough keypoints,
        else by its colour region and shape when its silhouette is clear, else None
        (it cannot be taught).
    """

    crop: np.ndarray = field(repr=False)
    roi: tuple[int, int, int, int]
    keypoints: Features = field(repr=False)
    colour: ColourModel = field(repr=False)
    histogram_image: np.ndarray = field(repr=False)
    detector: DetectorSettings
    min_keypoints: int
    min_colour_score: float = Thresholds().min_colour_score
    axis: ObjectAxis | None = None
    light: LightColour | None = field(default=None, repr=False)
    template: ShapeTemplate | None = field(default=None, repr=False)

    @property
    def histogram(self) -> np.ndarray:
        return self.colour.histogram

    @property
    def method(self) -> str | None:
        if self.enough_keypoints:
            return "features"
        return "shape" if self.template is not None else None

    @property
    def enough_keypoints(self) -> bool:
        return len(self.keypoints) >= self.min_keypoints

    def colour_problems(self) -> tuple[str, ...]:
        """Why the colour check may not separate this object later (empty if fine).

        Warnings, not refusals: the keypoints still identify the object, and its
        threshold can be set per model.
        """
        c, out = self.colour, []
        if c.background_like:
            share = 100 * (c.background_share or 1.0)
            out.append(
                f"The box has the colours of its surroundings (about {share:.0f} % of it "
                "matches the ring around it): either it lies inside a larger object "
                "(drag it around the whole object) or the object has its background's "
                "colours, and the colour check cannot tell it from its background (teach "
                "it on another background, or set its min colour score to 0 to rely on "
                "the keypoints alone).")
        elif c.ring_score is not None and c.ring_score >= 0.5 * self.min_colour_score:
            out.append(
                f"The surroundings score {c.ring_score:.0f} against this colour model "
                f"(the taught box {TAUGHT_SCORE:.0f}, min colour "
                f"{self.min_colour_score:.0f}): either the box cuts through the object "
                "(drag it around the whole object) or the background has the object's "
                "colours and could pass the colour check (teach it on another "
                "background, or raise its min colour score).")
        if not c.background_like and c.object_share < MIN_OBJECT_SHARE_WARN:
            out.append(
                f"The box is mostly background (the object about {100 * c.object_share:.0f} "
                "% of it): its colour is learnt from few pixels. Drag the box closer "
                "around the object.")
        return tuple(out)


def teach_preview(image: np.ndarray, roi, *, detector: DetectorSettings,
                  thresholds: Thresholds | None = None) -> TeachPreview:
    """Cut the crop, find its keypoints and its colour model (for a teach preview).

    Parameters
    ----------
    image : (H, W, 3) uint8
        The BGR frame the operator drew the box on (the ring around the box gives the
        background, :func:`services.vision.histogram.colour_model`).
    roi : (x, y, w, h)
        Pixels, wholly inside the image.
    detector : DetectorSettings, keyword-only
    thresholds : Thresholds, optional
        Sets the keypoints needed (``2 x min_inliers``) and the colour threshold the
        self-check compares with.

    Raises
    ------
    RoiError
        Empty or outside the image.
    VisionInputError
        Not an (H, W, 3) uint8 image.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 \
            or image.shape[2] != 3:
        raise VisionInputError(f"image must be (H, W, 3) uint8 BGR, got "
                               f"{getattr(image, 'shape', type(image).__name__)}")
    x, y, w, h = check_roi(roi, image.shape)
    crop = _readonly(image[y:y + h, x:x + w])
    kps = detect_features(crop, detector.create(), pad=CROP_PAD_PX)
    try:
        colour = colour_model(image, (x, y, w, h))
    except HistogramError as exc:  # check_roi passed, so only an unforeseen case
        raise VisionInputError(f"colour model of the box {x},{y},{w},{h}: {exc}") from None
    try:
        light = light_colour_model(image, (x, y, w, h))
    except HistogramError:  # every pixel of the box clipped: no light-stable colour
        light = None
    template = None if light is None else shape_template(image, (x, y, w, h), light.lut)
    thr = thresholds or Thresholds()
    return TeachPreview(crop, (x, y, w, h), kps, colour, histogram_image(colour.histogram),
                        detector, KEYPOINTS_PER_INLIER * thr.min_inliers,
                        thr.min_colour_score, object_axis(crop, colour.ring_histogram),
                        light, template)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def teach(image: np.ndarray, roi, *, name: str, detector: DetectorSettings,
          thresholds: Thresholds | None = None, grip_force_n: float = 8.0,
          created: str | None = None) -> Model:
    """Teach a model from a box on an image.

    Parameters
    ----------
    image : (H, W, 3) uint8
        BGR.
    roi : (x, y, w, h)
        Pixels, wholly inside the image.
    name : str, keyword-only
    detector : DetectorSettings, keyword-only
    thresholds : Thresholds, optional
        Defaults to :class:`Thresholds` (pass ``Thresholds.from_settings(...)``).
    grip_force_n : float, keyword-only
    created : str, optional
        ISO time; now (UTC) by default.

    Raises
    ------
    RoiError, TooFewKeypointsError, ModelNameError, VisionInputError
    """
    name = check_name(name)
    thr = thresholds or Thresholds()
    p = teach_preview(image, roi, detector=detector, thresholds=thr)
    return model_from_preview(p, name=name, thresholds=thr, grip_force_n=grip_force_n,
                              created=created)


def model_from_preview(p: TeachPreview, *, name: str, thresholds: Thresholds | None = None,
                       grip_force_n: float = 8.0, created: str | None = None) -> Model:
    """The model a teach preview describes (see :func:`teach`).

    Raises
    ------
    TooFewKeypointsError
        Too few keypoints for features and no clear silhouette for the shape method.
    """
    name = check_name(name)
    thr = thresholds or Thresholds()
    if p.method is None:
        raise TooFewKeypointsError(
            f"the crop {p.roi[2]}x{p.roi[3]} at {p.roi[0]},{p.roi[1]} has {len(p.keypoints)} "
            f"{p.detector.name} keypoints; at least {p.min_keypoints} are needed "
            f"({KEYPOINTS_PER_INLIER} x min_inliers {thr.min_inliers}) to find it by "
            "features, and its colour gives no clear outline to find it by shape: choose "
            "a box around the whole object, or a more textured region")
    axis, light = p.axis, p.light
    centre = None if axis is None else axis.centre_px
    if p.method == "shape" and centre is None:
        centre = tuple(float(v) for v in p.template.centroid)
    return Model(name, p.crop, p.roi, created or _now(), p.detector, p.histogram,
                 len(p.keypoints), thr, grip_force_n,
                 background_share=None if p.colour.background_like
                 else p.colour.background_share,
                 short_axis_deg=None if axis is None else axis.short_axis_deg,
                 centre_px=centre,
                 light_histogram=None if light is None else light.histogram,
                 reference_bgr=None if light is None or light.reference_bgr is None
                 else tuple(light.reference_bgr),
                 method=p.method,
                 outline_px=None if p.template is None else p.template.outline)


def _folder_slug(name: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "model"
    return slug.lstrip(".") or "model"


def _model_from_folder(folder: Path) -> Model:
    meta_path = folder / META_FILE
    if not meta_path.is_file():
        raise ModelFileError(f"{meta_path}: missing")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{meta_path}: not readable JSON ({exc})") from None
    try:
        fmt = meta.get("format")
        if fmt not in (FORMAT, FORMAT_V2, FORMAT_V1):
            raise ValueError(f"format {fmt!r}, expected {FORMAT!r}, {FORMAT_V2!r} or "
                             f"{FORMAT_V1!r}")
        light = meta.get("light_colour") if fmt == FORMAT else None
        # A first-version model has no colour section: its histogram is the whole
        # box's and its self-score is derived from the crop (Model.__post_init__).
        share = None if fmt == FORMAT_V1 else meta["colour"]["background_share"]
        crop_path = folder / str(meta["crop"]["file"])
        try:
            crop = read_image(crop_path)
        except ImageReadError as exc:
            raise ModelFileError(f"{crop_path}: {exc}") from None
        if crop.shape[:2] != (meta["crop"]["height"], meta["crop"]["width"]):
            raise ValueError(f"crop is {crop.shape[1]}x{crop.shape[0]}, metadata says "
                             f"{meta['crop']['width']}x{meta['crop']['height']}")
        det = meta["detector"]
        thr = meta["thresholds"]
        return Model(
            name=meta["name"], crop=crop, roi=tuple(meta["roi"]), created=str(meta["created"]),
            detector=DetectorSettings(str(det["name"]), tuple(dict(det["params"]).items())),
            histogram=np.asarray(meta["histogram"]["values"], dtype=np.float64),
            n_keypoints=int(meta["keypoints"]),
            thresholds=Thresholds(thr["min_inliers"], thr["min_colour_score"], thr["ratio"]),
            grip_force_n=float(meta["grip_force_n"]),
            background_share=None if share is None else float(share),
            # absent from models saved before the silhouette was measured
            short_axis_deg=(meta.get("shape") or {}).get("short_axis_deg"),
            centre_px=(meta.get("shape") or {}).get("centre_px"),
            light_histogram=None if light is None
            else np.asarray(light["values"], dtype=np.float64),
            reference_bgr=None if light is None else light["reference_bgr"],
            method=str(meta.get("method", "features")) if fmt == FORMAT else "features",
            outline_px=(meta.get("shape") or {}).get("outline_px") if fmt == FORMAT else None)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        what = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ModelFileError(f"{meta_path}: {what}") from None


def _write_json_atomic(path: Path, data: dict) -> None:
    fd, tmp = tempfile.mkstemp(prefix=".model-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ModelLibrary:
    """The models under one root folder: list, add, save, rename, delete, re-teach.

    Parameters
    ----------
    root : path
        Created on the first write.
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    # -- reading ---------------------------------------------------------------------
    def _folders(self) -> list[Path]:
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("."))

    def load(self) -> tuple[list[Model], list[str]]:
        """Every readable model, sorted by name, and one message per skipped folder.

        A corrupt or missing file skips its model only; the message names the file.
        """
        models: dict[str, Model] = {}
        problems: list[str] = []
        for folder in self._folders():
            try:
                m = _model_from_folder(folder)
            except (ModelFileError, VisionInputError, DetectorError) as exc:
                msg = str(exc)
                problems.append(msg if str(folder) in msg else f"{folder}: {msg}")
                continue
            if m.name in models:
                problems.append(f"{folder / META_FILE}: a second model named {m.name!r}; skipped")
                continue
            models[m.name] = m
        return [models[k] for k in sorted(models)], problems

    def _folder_of(self, name: str) -> Path:
        for folder in self._folders():
            try:
                meta = json.loads((folder / META_FILE).read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                continue
            if isinstance(meta, dict) and meta.get("name") == name:
                return folder
        raise ModelNotFoundError(f"no model named {name!r} in {self.root}")

    def names(self) -> list[str]:
        return [m.name for m in self.load()[0]]

    def get(self, name: str) -> Model:
        """The model called ``name`` (raises :class:`ModelNotFoundError`, :class:`ModelFileError`)."""
        return _model_from_folder(self._folder_of(name))

    # -- writing ---------------------------------------------------------------------
    def _write_folder(self, model: Model) -> Path:
        """Write a complete model folder under a hidden temporary name; return it."""
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.root / f".tmp-{uuid.uuid4().hex}"
        tmp.mkdir()
        try:
            ok, png = cv2.imencode(".png", np.ascontiguousarray(model.crop))
            if not ok:
                raise OSError(f"could not encode the crop of {model.name!r} as PNG")
            with open(tmp / CROP_FILE, "wb") as fh:
                fh.write(png.tobytes())
                fh.flush()
                os.fsync(fh.fileno())
            _write_json_atomic(tmp / META_FILE, model.metadata())
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return tmp

    def _free_folder(self, name: str) -> Path:
        slug = _folder_slug(name)
        target, n = self.root / slug, 2
        while target.exists():
            target, n = self.root / f"{slug}-{n}", n + 1
        return target

    def add(self, model: Model, *, replace: bool = False) -> Path:
        """Store a new model (or, with ``replace``, put it in place of its namesake).

        Returns
        -------
        Path
            The model's folder.

        Raises
        ------
        ModelExistsError
            If a model of that name exists and ``replace`` is False.
        """
        try:
            old = self._folder_of(model.name)
        except ModelNotFoundError:
            old = None
        if old is not None and not replace:
            raise ModelExistsError(f"a model named {model.name!r} already exists in "
                                   f"{self.root} ({old}); re-teach it to replace it")
        tmp = self._write_folder(model)
        if old is None:
            target = self._free_folder(model.name)
            os.rename(tmp, target)
            return target
        # Swap: the old folder steps aside under a hidden name, the new one takes its
        # place, then the old one is removed. A reader sees the old or the new model.
        aside = self.root / f".old-{uuid.uuid4().hex}"
        os.rename(old, aside)
        try:
            os.rename(tmp, old)
        except BaseException:
            os.rename(aside, old)
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        shutil.rmtree(aside, ignore_errors=True)
        return old

    def save(self, model: Model) -> Path:
        """Rewrite the metadata of an existing model (thresholds, grip force), atomically.

        The crop is not rewritten; use :meth:`add` with ``replace=True`` for a new crop.
        """
        folder = self._folder_of(model.name)
        stored = _model_from_folder(folder)
        if stored.crop.shape != model.crop.shape or not np.array_equal(stored.crop, model.crop):
            raise VisionInputError(f"model {model.name!r} has a different crop from the "
                                   "stored one; re-teach it instead of saving")
        _write_json_atomic(folder / META_FILE, model.metadata())
        return folder

    def rename(self, old_name: str, new_name: str) -> Model:
        """Rename a model (its metadata, then its folder)."""
        new_name = check_name(new_name)
        folder = self._folder_of(old_name)
        if new_name == old_name:
            return _model_from_folder(folder)
        try:
            other = self._folder_of(new_name)
        except ModelNotFoundError:
            other = None
        if other is not None:
            raise ModelExistsError(f"a model named {new_name!r} already exists ({other})")
        model = dataclasses.replace(_model_from_folder(folder), name=new_name)
        _write_json_atomic(folder / META_FILE, model.metadata())
        target = self._free_folder(new_name)
        os.rename(folder, target)
        return model

    def delete(self, name: str) -> None:
        """Remove a model's folder (renamed aside first, so it vanishes at once)."""
        folder = self._folder_of(name)
        aside = self.root / f".del-{uuid.uuid4().hex}"
        os.rename(folder, aside)
        shutil.rmtree(aside, ignore_errors=True)

    def reteach(self, name: str, image: np.ndarray, roi, *,
                detector: DetectorSettings | None = None) -> Model:
        """Replace a model's crop, ROI, histogram and creation time from a new box,
        keeping its name, thresholds and grip force."""
        old = self.get(name)
        new = teach(image, roi, name=name, detector=detector or old.detector,
                    thresholds=old.thresholds, grip_force_n=old.grip_force_n)
        self.add(new, replace=True)
        return new
