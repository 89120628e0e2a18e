"""Shared pieces of the SURF implementation: scratch memory, the block-averaged
pyramid and the keypoint arrays."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_BT = cv2.BORDER_REPLICATE


# ----------------------------------------------------------------------------------
# scratch memory
# ----------------------------------------------------------------------------------

class _Workspace:
    """Named scratch arrays, reused from call to call (re-allocated when a shape or
    dtype changes). Not shared between threads (``Surf`` keeps one per thread)."""

    def __init__(self):
        self.arrays: dict[object, np.ndarray] = {}

    def get(self, name, shape, dtype=np.float32) -> np.ndarray:
        a = self.arrays.get(name)
        shape = tuple(int(v) for v in shape)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = np.empty(shape, dtype)
            self.arrays[name] = a
        return a

    def rows(self, name, n, shape_tail, dtype=np.float32) -> np.ndarray:
        """A C-contiguous (n, *shape_tail) view of a buffer that only grows."""
        a = self.arrays.get(name)
        if a is None or a.shape[0] < n or a.shape[1:] != tuple(shape_tail) or a.dtype != dtype:
            a = np.empty((max(n, 1),) + tuple(shape_tail), dtype)
            self.arrays[name] = a
        return a[:n]


# ----------------------------------------------------------------------------------
# pyramid of block-averaged images (§3.3)
# ----------------------------------------------------------------------------------

class _Pyramid:
    """Level ``o`` is the image averaged over 2**o x 2**o blocks (float32; level 0 is
    the uint8 input). Level pixel ``j`` covers full-resolution pixels
    ``g*j ... g*j + g - 1`` (``g = 2**o``), centre ``g*j + (g - 1)/2``. Every box filter
    of octave ``o`` has sides that are multiples of g (§3.3: filter sizes and sampling
    step double per octave; as in OpenCV the base 9x9 pattern is scaled by ``2**o``),
    so it is an exact box sum on level ``o`` - equivalent to evaluating it on the
    integral image (§3.1) at the octave's sampling step.
    """

    def __init__(self, gray: np.ndarray, ws: _Workspace):
        self.levels: list[np.ndarray] = [gray]
        self.ws = ws

    def level(self, o: int) -> np.ndarray | None:
        while len(self.levels) <= o:
            prev = self.levels[-1]
            h, w = prev.shape[0] // 2, prev.shape[1] // 2
            if h < 1 or w < 1:
                return None
            src = prev[: 2 * h, : 2 * w]
            if src.dtype != np.float32:
                buf = self.ws.get(("level0-f32",), src.shape)
                np.copyto(buf, src)
                src = buf
            dst = self.ws.get(("level", len(self.levels)), (h, w))
            cv2.resize(src, (w, h), dst=dst, interpolation=cv2.INTER_AREA)
            self.levels.append(dst)
        return self.levels[o]

    def max_level(self) -> int:
        h, w = self.levels[0].shape
        return max(0, int(math.floor(math.log2(min(h, w)))))


@dataclass
class _Points:
    """Keypoints as parallel arrays (full-resolution coordinates)."""

    x: np.ndarray  # float64 (N,)
    y: np.ndarray
    size: np.ndarray  # filter side L; scale s = 1.2 * size / 9
    angle: np.ndarray
    response: np.ndarray
    octave: np.ndarray  # int
    class_id: np.ndarray  # int

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, idx) -> _Points:
        return _Points(*(getattr(self, f)[idx] for f in
                         ("x", "y", "size", "angle", "response", "octave", "class_id")))

    @staticmethod
    def concat(parts: list[_Points]) -> _Points:
        if not parts:
            e = np.zeros(0)
            ei = np.zeros(0, np.int64)
            return _Points(e, e, e, e, e, ei, ei)
        return _Points(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                         ("x", "y", "size", "angle", "response", "octave", "class_id")))

    def to_keypoints(self) -> tuple[cv2.KeyPoint, ...]:
        KP = cv2.KeyPoint
        return tuple(KP(x, y, s, a, r, o, c) for x, y, s, a, r, o, c in zip(
            self.x.tolist(), self.y.tolist(), self.size.tolist(), self.angle.tolist(),
            self.response.tolist(), self.octave.tolist(), self.class_id.tolist(), strict=True))

    @staticmethod
    def from_keypoints(kps) -> _Points:
        n = len(kps)
        a = np.empty((n, 5))
        oc = np.empty((n, 2), np.int64)
        for i, kp in enumerate(kps):
            if not isinstance(kp, cv2.KeyPoint):
                raise ValueError(f"keypoints must be cv2.KeyPoint, item {i} is {type(kp).__name__}")
            a[i] = (kp.pt[0], kp.pt[1], kp.size, kp.angle, kp.response)
            oc[i] = (kp.octave, kp.class_id)
        return _Points(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], oc[:, 0], oc[:, 1])
