"""The public ``Surf`` class, with the interface of OpenCV's ``cv2.Feature2D``."""

from __future__ import annotations

import math
import threading
import time

import cv2
import numpy as np

from ._common import _Points, _Pyramid, _Workspace
from ._descriptor import _buckets, _describe, _HaarMaps
from ._detector import _detect_octave, _interpolate
from ._input import _as_gray, _check_mask

# ----------------------------------------------------------------------------------
# public class
# ----------------------------------------------------------------------------------

class Surf:
    """SURF detector and descriptor with the interface of OpenCV's ``cv2.Feature2D``.

    Parameters
    ----------
    hessian_threshold : float, default 100.0
        Keep maxima with ``det(H) > hessian_threshold`` (det on 0-255 intensities,
        area-normalised responses, as OpenCV). Finite, >= 0.
    n_octaves : int, default 4
        Number of octaves (>= 1).
    n_octave_layers : int, default 3
        Layers per octave in which maxima are sought (>= 1); ``n_octave_layers + 2``
        filters are evaluated per octave.
    extended : bool, default False
        128-element descriptors instead of 64.
    upright : bool, default False
        U-SURF: no orientation assignment; every keypoint gets ``angle = 0.0``.

    Raises
    ------
    ValueError
        On a negative or non-finite threshold or counts < 1.

    Notes
    -----
    Keypoint conventions are listed in the package docstring. An instance may be used
    from several threads: scratch buffers are kept per thread (``release_buffers``
    frees the calling thread's). Choices where the paper leaves room, or where we
    follow OpenCV instead:

    * box sums divided by each box's own area (OpenCV) rather than by the mask size;
    * octave ``o`` filters are the 9x9 pattern scaled by ``2**o`` (OpenCV), evaluated
      exactly on the ``2**o``-block-averaged image;
    * interpolated extrema are kept up to 1 sample step of offset (0.5 lost 7 % of
      repeatability on the Oxford set);
    * the pi/3 orientation window slides in 5 degree steps;
    * Haar wavelet sides are rounded to whole pixels of the pyramid level they are
      sampled from (relative error <= 1/6), samples are bilinear, and samples outside
      the image read zero response.
    """

    def __init__(self, hessian_threshold: float = 100.0, n_octaves: int = 4,
                 n_octave_layers: int = 3, extended: bool = False, upright: bool = False):
        self.setHessianThreshold(hessian_threshold)
        self.setNOctaves(n_octaves)
        self.setNOctaveLayers(n_octave_layers)
        self.setExtended(extended)
        self.setUpright(upright)
        self.last_timing: dict[str, float] = {}
        self._local = threading.local()

    def _workspace(self) -> _Workspace:
        ws = getattr(self._local, "ws", None)
        if ws is None:
            ws = self._local.ws = _Workspace()
        return ws

    def release_buffers(self) -> None:
        """Free the scratch arrays this thread keeps between calls (about 20 float32
        images' worth for the largest image seen)."""
        self._local.ws = None

    # ----- parameters --------------------------------------------------------------
    def getHessianThreshold(self) -> float:
        return self._threshold

    def setHessianThreshold(self, value: float) -> None:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"hessian_threshold must be a finite number >= 0, got {value!r}") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"hessian_threshold must be a finite number >= 0, got {value!r}")
        self._threshold = v

    @staticmethod
    def _count(name: str, value) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        return int(value)

    def getNOctaves(self) -> int:
        return self._n_octaves

    def setNOctaves(self, value: int) -> None:
        self._n_octaves = self._count("n_octaves", value)

    def getNOctaveLayers(self) -> int:
        return self._n_layers

    def setNOctaveLayers(self, value: int) -> None:
        self._n_layers = self._count("n_octave_layers", value)

    def getExtended(self) -> bool:
        return self._extended

    def setExtended(self, value: bool) -> None:
        self._extended = bool(value)

    def getUpright(self) -> bool:
        return self._upright

    def setUpright(self, value: bool) -> None:
        self._upright = bool(value)

    def descriptorSize(self) -> int:
        """64, or 128 when extended."""
        return 128 if self._extended else 64

    def descriptorType(self) -> int:
        """``cv2.CV_32F``."""
        return cv2.CV_32F

    def defaultNorm(self) -> int:
        """``cv2.NORM_L2``."""
        return cv2.NORM_L2

    def getDefaultName(self) -> str:
        return "Feature2D.SURF"

    def __repr__(self) -> str:
        return (f"Surf(hessian_threshold={self._threshold!r}, n_octaves={self._n_octaves}, "
                f"n_octave_layers={self._n_layers}, extended={self._extended}, "
                f"upright={self._upright})")

    # ----- internals ---------------------------------------------------------------
    def _detect_points(self, pyr: _Pyramid, mask: np.ndarray | None) -> _Points:
        cands = []
        for o in range(self._n_octaves):
            lev = pyr.level(o)
            if lev is None:
                break
            cands.append((o, _detect_octave(lev, o, self._n_layers, self._threshold, pyr.ws)))
        pts = _interpolate(cands)
        if mask is not None and len(pts):
            h, w = mask.shape
            xi = np.clip(np.rint(pts.x).astype(np.int64), 0, w - 1)
            yi = np.clip(np.rint(pts.y).astype(np.int64), 0, h - 1)
            pts = pts.take(mask[yi, xi] != 0)
        return pts

    def _describe_points(self, pyr: _Pyramid, pts: _Points) -> tuple[_Points, np.ndarray]:
        n = len(pts)
        if n == 0:
            return pts, np.zeros((0, self.descriptorSize()), np.float32)
        max_level = pyr.max_level()
        maps = _HaarMaps(pyr, pyr.ws)
        # sort by descriptor bucket so that each bucket is one contiguous block
        o, hsz = _buckets(2.4 / 9.0 * pts.size, max_level)
        order = np.argsort(o * 4096 + hsz, kind="stable")
        sp = pts.take(order)
        sp.angle, desc = _describe(maps, max_level, sp, self._upright, self._extended)
        inv = np.empty_like(order)
        inv[order] = np.arange(n)
        return sp.take(inv), desc[inv]

    # ----- cv2.Feature2D interface ---------------------------------------------------
    def detect(self, image: np.ndarray, mask: np.ndarray | None = None) -> tuple[cv2.KeyPoint, ...]:
        """Detect keypoints (Fast-Hessian, §3) and, unless ``upright``, assign their
        orientation (§4.1).

        Parameters
        ----------
        image : ndarray uint8, (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA
        mask : ndarray uint8 (H, W) or None; keypoints whose rounded centre falls on a
            zero are dropped.

        Returns
        -------
        tuple of cv2.KeyPoint
            In octave, layer, row-major order. Same keypoints (and angles) as
            ``detectAndCompute``.

        Raises
        ------
        ValueError
            If the image or mask is not as described.
        """
        gray = _as_gray(image)
        mask = _check_mask(mask, gray.shape)
        pyr = _Pyramid(gray, self._workspace())
        pts = self._detect_points(pyr, mask)
        if not self._upright and len(pts):
            max_level = pyr.max_level()
            o, hsz = _buckets(2.4 / 9.0 * pts.size, max_level)
            order = np.argsort(o * 4096 + hsz, kind="stable")
            ang, _ = _describe(_HaarMaps(pyr, pyr.ws), max_level, pts.take(order), False, False, True)
            pts.angle[order] = ang
        return pts.to_keypoints()

    def compute(self, image: np.ndarray, keypoints) -> tuple[tuple[cv2.KeyPoint, ...], np.ndarray]:
        """Describe given keypoints (§4).

        Orientation is (re)assigned (§4.1) unless ``upright``; keypoints whose centre
        is not on the image (or not finite) or whose size is not > 0 are dropped, as
        OpenCV drops keypoints it cannot describe.

        Returns
        -------
        keypoints : tuple of cv2.KeyPoint, in the given order
        descriptors : ndarray float32 (N, 64) or (N, 128)
        """
        gray = _as_gray(image)
        return self._compute(_Pyramid(gray, self._workspace()), keypoints)

    def _compute(self, pyr: _Pyramid, keypoints):
        if keypoints is None:
            keypoints = ()
        pts = _Points.from_keypoints(list(keypoints))
        h, w = pyr.levels[0].shape
        with np.errstate(invalid="ignore"):
            ok = (np.isfinite(pts.size) & (pts.size > 0) & (pts.x >= -0.5) & (pts.x < w - 0.5)
                  & (pts.y >= -0.5) & (pts.y < h - 0.5))
        if not ok.all():
            pts = pts.take(ok)
        pts, desc = self._describe_points(pyr, pts)
        return pts.to_keypoints(), desc

    def detectAndCompute(self, image: np.ndarray, mask: np.ndarray | None = None,
                         useProvidedKeypoints: bool = False, keypoints=None):
        """Detect keypoints and compute their descriptors in one pass.

        Parameters
        ----------
        image : ndarray uint8, (H, W), (H, W, 3) BGR or (H, W, 4) BGRA
        mask : ndarray uint8 (H, W) or None
        useProvidedKeypoints : bool
            If true, describe ``keypoints`` instead of detecting (as ``compute``).
        keypoints : sequence of cv2.KeyPoint, used only with ``useProvidedKeypoints``.

        Returns
        -------
        keypoints : tuple of cv2.KeyPoint
        descriptors : ndarray float32 (N, 64) or (N, 128)

        Timings of the last call (seconds) are left in ``self.last_timing``
        (``detect``, ``describe``).
        """
        gray = _as_gray(image)
        mask = _check_mask(mask, gray.shape)
        t0 = time.perf_counter()
        pyr = _Pyramid(gray, self._workspace())
        if useProvidedKeypoints:
            return self._compute(pyr, keypoints)
        pts = self._detect_points(pyr, mask)
        t1 = time.perf_counter()
        pts, desc = self._describe_points(pyr, pts)
        kps = pts.to_keypoints()
        t2 = time.perf_counter()
        self.last_timing = {"detect": t1 - t0, "describe": t2 - t1}
        return kps, desc
