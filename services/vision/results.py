"""Immutable results of identification: one :class:`Detection` per candidate, and the
:class:`Identification` of a whole frame.

They cross from the vision worker to the GUI thread as they are (frozen dataclasses
holding read-only numpy arrays), and carry everything the overlays draw: keypoints,
matches, the outline, the centre, the angle, the scores and, on request, the
back-projection images.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from services.vision.features import Features

__all__ = ["Rejection", "StageTimings", "Detection", "Identification"]


class Rejection(enum.Enum):
    """Why a candidate was not accepted."""

    TOO_FEW_MATCHES = "too few matches"
    BAD_HOMOGRAPHY = "bad homography"
    WRONG_COLOUR = "wrong colour"
    #: the texture-poor method (services.vision.region): the region's outline is not
    #: the model's, or no region of the model's colour and size is in view
    WRONG_SHAPE = "wrong shape"
    NO_REGION = "no colour region"


@dataclass(frozen=True)
class StageTimings:
    """Wall time of each identification stage, milliseconds.

    For a :class:`Detection`: ``detect_ms`` is the frame's (shared by all models),
    ``match_ms`` its model's k-NN matching, ``homography_ms`` and ``colour_ms`` its own
    round. For an :class:`Identification`: the frame's totals over all models.
    """

    detect_ms: float = 0.0
    match_ms: float = 0.0
    homography_ms: float = 0.0
    colour_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        return self.detect_ms + self.match_ms + self.homography_ms + self.colour_ms


@dataclass(frozen=True)
class Detection:
    """One candidate instance of a model in a frame, accepted or rejected.

    Attributes
    ----------
    model_name : str
    reason : Rejection or None
        None when accepted.
    detail : str
        A one-line explanation with the figures ("12 inliers >= 12, colour 181 >= 60").
    instance : int
        Search round that produced it (0 = the strongest instance of this model).
    n_matches : int
        Ratio-test matches available to this round.
    inliers : int
        RANSAC inliers of the homography (0 when none was estimated).
    inlier_ratio : float
        ``inliers / n_matches`` (0 when there were no matches).
    colour_score : float or None
        Mean back projection inside the outline relative to the model's own over its
        teaching box, which scores 200 (``histogram.TAUGHT_SCORE``); None when not
        reached.
    corners : (4, 2) float64 or None
        The model crop's outline in the frame (top-left, top-right, bottom-right,
        bottom-left of the crop), pixels; None when no homography was estimated.
    centre : (2,) float64 or None
        Projection of the crop's centre, pixels (x, y).
    angle_deg : float or None
        In-plane rotation: direction of the model's x axis in the image at the centre,
        measured from the image x axis towards the image y axis (clockwise on screen,
        since image y points down), in [0, 360).
    homography : (3, 3) float64 or None
        Maps model-crop pixels to frame pixels.
    model_points, frame_points : (K, 2) float32
        The matches of this round (crop coordinates, frame coordinates), for the
        match-lines overlay.
    inlier_mask : (K,) bool
        Which of those matches are RANSAC inliers.
    timings : StageTimings
    method : {"features", "shape"}
        The identification method that produced it: keypoints + homography, or
        (texture-poor model) colour region + outline shape, whose ``homography`` is the
        similarity transform fitted to the region and which has no matches.
    shape_score : float or None
        The shape method's outline overlap (intersection over union), 0-1.
    """

    model_name: str
    reason: Rejection | None
    detail: str
    instance: int
    n_matches: int
    inliers: int
    inlier_ratio: float
    colour_score: float | None
    corners: np.ndarray | None
    centre: np.ndarray | None
    angle_deg: float | None
    homography: np.ndarray | None
    model_points: np.ndarray = field(repr=False)
    frame_points: np.ndarray = field(repr=False)
    inlier_mask: np.ndarray = field(repr=False)
    timings: StageTimings = field(default_factory=StageTimings)
    method: str = "features"
    shape_score: float | None = None

    @property
    def accepted(self) -> bool:
        return self.reason is None

    def to_dict(self) -> dict:
        """JSON-ready summary (no match arrays)."""
        def lst(a):
            return None if a is None else np.round(np.asarray(a, float), 2).tolist()

        t = self.timings
        return {
            "model": self.model_name,
            "accepted": self.accepted,
            "reason": None if self.reason is None else self.reason.value,
            "detail": self.detail,
            "instance": self.instance,
            "matches": self.n_matches,
            "inliers": self.inliers,
            "inlier_ratio": round(self.inlier_ratio, 3),
            "colour_score": None if self.colour_score is None else round(self.colour_score, 1),
            "method": self.method,
            "shape_score": None if self.shape_score is None else round(self.shape_score, 3),
            "centre": lst(self.centre),
            "angle_deg": None if self.angle_deg is None else round(self.angle_deg, 2),
            "corners": lst(self.corners),
            "timings_ms": {"detect": round(t.detect_ms, 2), "match": round(t.match_ms, 2),
                           "homography": round(t.homography_ms, 2),
                           "colour": round(t.colour_ms, 2)},
        }


@dataclass(frozen=True)
class Identification:
    """Everything identification found in one frame.

    Attributes
    ----------
    detections : tuple of Detection
        Accepted and rejected, model by model, strongest instance first.
    frame_features : Features
        The frame's keypoints (computed once, shared by all models).
    frame_shape : tuple of int
        (H, W) of the frame.
    detector : str
        Name of the detector used.
    timings : StageTimings
        Totals for the frame over all models.
    back_projections : Mapping[str, (H, W) uint8]
        Each model's back-projection image, when requested (else empty).
    """

    detections: tuple[Detection, ...]
    frame_features: Features = field(repr=False)
    frame_shape: tuple[int, int]
    detector: str
    timings: StageTimings
    back_projections: MappingProxyType = field(default_factory=lambda: MappingProxyType({}),
                                               repr=False)

    @property
    def accepted(self) -> tuple[Detection, ...]:
        return tuple(d for d in self.detections if d.accepted)

    @property
    def rejected(self) -> tuple[Detection, ...]:
        return tuple(d for d in self.detections if not d.accepted)

    def for_model(self, name: str) -> tuple[Detection, ...]:
        return tuple(d for d in self.detections if d.model_name == name)
