"""Keypoint detectors and k-NN ratio-test matching for identification.

:func:`make_detector` builds one of the selectable detectors: the project's own SURF
(:class:`services.vision.surf.Surf`, the paper's choice and the default), or OpenCV's
SIFT, ORB and AKAZE. Every detector is used through ``detectAndCompute(gray, mask)``.
:func:`detect_features` turns OpenCV's keypoint objects into plain arrays
(:class:`Features`), which cross threads and feed overlays without holding cv2 objects.

:class:`RatioMatcher` holds a model's descriptors and matches a frame's against them
with k-NN (k = 2) and Lowe's ratio test. The frame is the query and the model the
train set, so that several instances of the model in one frame do not defeat the
ratio test (with the model as query, two instances would be each other's second-best
neighbour and both would be discarded).

References
----------
Bay, H., Tuytelaars, T. and Van Gool, L., "SURF: Speeded Up Robust Features", ECCV 2006.
Lowe, D. G., "Distinctive image features from scale-invariant keypoints", IJCV 60(2),
2004, section 7.1 (the ratio test).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

__all__ = [
    "DETECTORS",
    "DetectorSettings",
    "DetectorError",
    "Features",
    "RatioMatcher",
    "make_detector",
    "detect_features",
    "descriptor_norm",
    "to_gray",
]

DETECTORS = ("SURF", "SIFT", "ORB", "AKAZE")

# Defaults tuned for 640 x 480 frames of a table with a few objects: enough keypoints
# to find a 100-pixel object, few enough for the 50 ms budget of five models.
_DEFAULT_PARAMS: dict[str, dict[str, Any]] = {
    "SURF": {"hessian_threshold": 400.0},
    "SIFT": {"nfeatures": 1500},
    "ORB": {"nfeatures": 1500},
    "AKAZE": {"threshold": 0.001},
}


class DetectorError(ValueError):
    """An unknown detector name or parameter; the message names what arrived."""


@dataclass(frozen=True)
class DetectorSettings:
    """A detector's name and its parameters, as stored with a model.

    ``params`` holds (name, value) pairs in OpenCV's (or :class:`Surf`'s) keyword names;
    omitted parameters take the defaults of :func:`make_detector`.
    """

    name: str = "SURF"
    params: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.name not in DETECTORS:
            raise DetectorError(f"unknown detector {self.name!r}; expected one of {DETECTORS}")
        object.__setattr__(self, "params", tuple(sorted(dict(self.params).items())))

    @classmethod
    def of(cls, name: str, **params: Any) -> DetectorSettings:
        """``DetectorSettings.of("SIFT", nfeatures=800)``."""
        name = str(name).upper()
        return cls(name, tuple({**_DEFAULT_PARAMS.get(name, {}), **params}.items()))

    @classmethod
    def from_settings(cls, vision) -> DetectorSettings:
        """The detector a :class:`services.settings.VisionSettings` chooses (the SURF
        Hessian threshold among them)."""
        if vision.detector.upper() == "SURF":
            return cls.of("SURF", hessian_threshold=float(vision.hessian_threshold))
        return cls.of(vision.detector)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready ``{"name": ..., "params": {...}}``."""
        return {"name": self.name, "params": dict(self.params)}

    def create(self):
        """A fresh detector object (see :func:`make_detector`)."""
        return make_detector(self.name, **dict(self.params))

    @property
    def norm(self) -> int:
        return descriptor_norm(self.name)


def descriptor_norm(name: str) -> int:
    """The descriptor distance of a detector: L2 for SURF/SIFT, Hamming for ORB/AKAZE."""
    name = str(name).upper()
    if name not in DETECTORS:
        raise DetectorError(f"unknown detector {name!r}; expected one of {DETECTORS}")
    return cv2.NORM_HAMMING if name in ("ORB", "AKAZE") else cv2.NORM_L2


def make_detector(name: str, **params: Any):
    """Build a keypoint detector and descriptor extractor.

    Parameters
    ----------
    name : {"SURF", "SIFT", "ORB", "AKAZE"}
        Case-insensitive.
    **params
        Constructor keywords: ``hessian_threshold`` etc. for SURF (see
        :class:`services.vision.surf.Surf`), OpenCV's names for the others
        (``nfeatures``, ``contrastThreshold``, ``threshold`` ...). Missing ones take
        this module's defaults.

    Returns
    -------
    object
        With ``detectAndCompute(image, mask) -> (keypoints, descriptors)``.

    Raises
    ------
    DetectorError
        For an unknown name or a parameter the detector does not take.
    """
    key = str(name).upper()
    if key not in DETECTORS:
        raise DetectorError(f"unknown detector {name!r}; expected one of {DETECTORS}")
    kw = {**_DEFAULT_PARAMS[key], **params}
    try:
        if key == "SURF":
            from services.vision.surf import Surf

            return Surf(**kw)
        if key == "SIFT":
            return cv2.SIFT_create(**kw)
        if key == "ORB":
            return cv2.ORB_create(**kw)
        akaze = getattr(cv2, "AKAZE_create", None) or cv2.xfeatures2d.AKAZE_create
        return akaze(**kw)
    except (TypeError, ValueError, cv2.error) as exc:  # Surf raises ValueError on bad values
        raise DetectorError(f"{key} does not accept parameters {kw!r}: {exc}") from None


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grey from (H, W) or (H, W, 3) BGR uint8; never modifies the input."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W) or (H, W, 3) uint8 image, got "
                         f"{getattr(image, 'shape', type(image).__name__)} "
                         f"{getattr(image, 'dtype', '')}")
    if image.ndim == 3:
        if image.shape[2] != 3:
            raise ValueError(f"expected 3 colour channels (BGR), got shape {image.shape}")
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


@dataclass(frozen=True)
class Features:
    """Keypoints and descriptors of one image, as arrays.

    Attributes
    ----------
    points : (N, 2) float32
        Keypoint positions (x, y), pixels (OpenCV's convention: pixel centres at
        integer coordinates).
    sizes : (N,) float32
        Keypoint diameters, pixels.
    angles : (N,) float32
        Keypoint orientations, degrees (-1 when the detector gives none).
    responses : (N,) float32
        Detector responses.
    descriptors : (N, D) float32 or uint8
        One row per keypoint; an empty (0, D) array when there are none.
    """

    points: np.ndarray
    sizes: np.ndarray
    angles: np.ndarray
    responses: np.ndarray
    descriptors: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def empty(cls, descriptor_size: int = 64, dtype=np.float32) -> Features:
        z = np.zeros(0, dtype=np.float32)
        return cls(np.zeros((0, 2), np.float32), z, z, z, np.zeros((0, descriptor_size), dtype))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def detect_features(image: np.ndarray, detector, *, mask: np.ndarray | None = None,
                    pad: int = 0) -> Features:
    """Detect keypoints and compute descriptors on the grey image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        Grey or BGR (converted to grey: SURF works on intensity).
    detector : object
        From :func:`make_detector`.
    mask : (H, W) uint8, optional
        Where keypoints may be detected (non-zero).
    pad : int, keyword-only
        Surround the image by this many pixels of its mean grey before detecting, and
        keep only keypoints on the image itself. For small model crops: ORB and AKAZE
        find no keypoint within about 30 px of an image border (their descriptor
        patch must fit), which leaves a 140 x 65 crop with a handful; padded, the
        crop's own corners and edges are described too.

    Returns
    -------
    Features
        Read-only arrays.
    """
    gray = to_gray(image)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != gray.shape:
            raise ValueError(f"mask must be {gray.shape}, got {mask.shape}")
        mask = (mask != 0).astype(np.uint8) * 255
    pad = int(pad)
    if pad < 0:
        raise ValueError(f"pad must be >= 0, got {pad!r}")
    if pad:
        inner = mask if mask is not None else np.full(gray.shape, 255, np.uint8)
        fill = int(round(float(gray.mean())))
        gray = cv2.copyMakeBorder(gray, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=fill)
        mask = cv2.copyMakeBorder(inner, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
    kps, desc = detector.detectAndCompute(gray, mask)
    n = len(kps)
    if n == 0 or desc is None:
        return Features.empty()
    pts = np.array([k.pt for k in kps], dtype=np.float32).reshape(n, 2) - pad
    sizes = np.array([k.size for k in kps], dtype=np.float32)
    angles = np.array([k.angle for k in kps], dtype=np.float32)
    resp = np.array([k.response for k in kps], dtype=np.float32)
    desc = np.ascontiguousarray(desc)
    return Features(_frozen(pts), _frozen(sizes), _frozen(angles), _frozen(resp), _frozen(desc))


class RatioMatcher:
    """k-NN (k = 2) matching against one model's descriptors, with Lowe's ratio test.

    Parameters
    ----------
    train_descriptors : (M, D) float32 or uint8
        The model's descriptors (the train set).
    norm : int
        ``cv2.NORM_L2`` or ``cv2.NORM_HAMMING`` (see :func:`descriptor_norm`).

    Notes
    -----
    Exact (brute-force) nearest neighbours. For L2 the squared distances come from one
    matrix product, ``|q|^2 + |t|^2 - 2 q t^T``, and the two nearest per row from two
    minimum passes: with a few hundred model descriptors and about a thousand frame
    descriptors this measured about three times faster than ``cv2.BFMatcher.knnMatch``
    plus unpacking its ``DMatch`` lists in Python (one core, 800 x 150 descriptors). Binary
    descriptors use ``cv2.BFMatcher`` with the Hamming norm.
    """

    def __init__(self, train_descriptors: np.ndarray, *, norm: int) -> None:
        d = np.asarray(train_descriptors)
        if d.ndim != 2:
            raise ValueError(f"descriptors must be (M, D), got shape {d.shape}")
        want = np.uint8 if norm in (cv2.NORM_HAMMING, cv2.NORM_HAMMING2) else np.float32
        if d.dtype != want:
            raise ValueError(f"descriptors for this norm must be {np.dtype(want)}, got {d.dtype}")
        self._train = np.ascontiguousarray(d)
        self._norm = norm
        if norm == cv2.NORM_L2:
            self._train_t = np.ascontiguousarray(self._train.T)
            self._train_sq = np.einsum("ij,ij->i", self._train, self._train)
        else:
            self._bf = cv2.BFMatcher(norm, crossCheck=False)

    def __len__(self) -> int:
        return int(self._train.shape[0])

    def match(self, query_descriptors: np.ndarray, *, ratio: float) -> np.ndarray:
        """Ratio-test matches of query descriptors against the model.

        Parameters
        ----------
        query_descriptors : (N, D)
            The frame's descriptors, same dtype and width as the model's.
        ratio : float, keyword-only
            Keep a match when its distance < ``ratio`` x the second-nearest distance,
            0 < ratio < 1.

        Returns
        -------
        (K, 2) int32
            Rows (query index, train index) of the kept matches, by query index.
        """
        if not 0.0 < ratio < 1.0:
            raise ValueError(f"ratio must be in (0, 1), got {ratio!r}")
        q = np.asarray(query_descriptors)
        if q.ndim != 2 or q.shape[0] == 0 or len(self) < 2:
            return np.zeros((0, 2), np.int32)
        if q.dtype != self._train.dtype or q.shape[1] != self._train.shape[1]:
            raise ValueError(f"query descriptors {q.shape} {q.dtype} do not fit the model's "
                             f"{self._train.shape} {self._train.dtype}")
        if self._norm != cv2.NORM_L2:
            knn = self._bf.knnMatch(q, self._train, k=2)
            rows = [(m[0].queryIdx, m[0].trainIdx) for m in knn
                    if len(m) == 2 and m[0].distance < ratio * m[1].distance]
            return np.array(rows, dtype=np.int32).reshape(-1, 2)
        d2 = q @ self._train_t
        d2 *= -2.0
        d2 += self._train_sq[None, :]
        d2 += np.einsum("ij,ij->i", q, q)[:, None]
        rows = np.arange(len(q))
        best = np.argmin(d2, axis=1)
        d_best = np.maximum(d2[rows, best], 0.0)
        d2[rows, best] = np.inf
        d_second = np.maximum(d2.min(axis=1), 0.0)
        keep = d_best < (ratio * ratio) * d_second      # d1 < ratio * d2, squared
        return np.stack([np.flatnonzero(keep), best[keep]], axis=1).astype(np.int32)
