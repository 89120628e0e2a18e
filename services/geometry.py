"""Rigid transforms, robot poses and pinhole intrinsics shared by the cell and the vision.

Conventions (documented in ``docs/protocols.md`` too):

* Lengths are millimetres, angles in poses are degrees.
* A robot pose ``(x, y, z, rx, ry, rz)`` is the flange frame in the robot base frame.
  Its rotation is ``R = Rx(rx) @ Ry(ry) @ Rz(rz)``: successive rotations about the
  moving x, then y, then z axes. This is the Stäubli (VAL3) convention.
* A homogeneous transform ``T_a_b`` is a (4, 4) float64 array mapping coordinates in
  frame ``b`` to frame ``a``: ``p_a = T_a_b @ p_b``.
* The camera frame is OpenCV's: x to the right of the image, y down, z along the
  optical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Pose",
    "CameraIntrinsics",
    "rot_x",
    "rot_y",
    "rot_z",
    "pose_to_matrix",
    "matrix_to_pose",
    "invert",
    "translation",
    "transform_points",
]


def rot_x(deg: float) -> np.ndarray:
    """(3, 3) rotation about x by ``deg`` degrees."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> np.ndarray:
    """(3, 3) rotation about y by ``deg`` degrees."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(deg: float) -> np.ndarray:
    """(3, 3) rotation about z by ``deg`` degrees."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def translation(x: float, y: float, z: float) -> np.ndarray:
    """(4, 4) pure translation."""
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform, using R^T rather than a general inverse."""
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got shape {t.shape}")
    out = np.eye(4)
    r = t[:3, :3]
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


def transform_points(t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply (4, 4) ``t`` to (N, 3) or (3,) points; returns the same shape."""
    pts = np.asarray(pts, dtype=float)
    flat = pts.reshape(-1, 3)
    out = flat @ t[:3, :3].T + t[:3, 3]
    return out.reshape(pts.shape)


@dataclass(frozen=True)
class Pose:
    """A flange (or any frame's) pose: position in mm, Stäubli XYZ angles in degrees."""

    x: float
    y: float
    z: float
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z", "rx", "ry", "rz"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"Pose.{name} must be a finite number, got {v!r}")

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (float(self.x), float(self.y), float(self.z),
                float(self.rx), float(self.ry), float(self.rz))

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z], dtype=float)

    def matrix(self) -> np.ndarray:
        return pose_to_matrix(self)

    @classmethod
    def from_matrix(cls, t: np.ndarray) -> Pose:
        return matrix_to_pose(t)

    def distance_to(self, other: Pose) -> float:
        """Euclidean distance between the two positions, mm."""
        return float(np.linalg.norm(self.position - other.position))


def pose_to_matrix(pose: Pose | tuple | list | np.ndarray) -> np.ndarray:
    """(4, 4) transform of a pose ``(x, y, z, rx, ry, rz)``; R = Rx(rx) Ry(ry) Rz(rz)."""
    if isinstance(pose, Pose):
        x, y, z, rx, ry, rz = pose.as_tuple()
    else:
        vals = np.asarray(pose, dtype=float).ravel()
        if vals.shape != (6,):
            raise ValueError(f"a pose has 6 values (x y z rx ry rz), got {vals.shape[0]}")
        x, y, z, rx, ry, rz = vals
    t = np.eye(4)
    t[:3, :3] = rot_x(rx) @ rot_y(ry) @ rot_z(rz)
    t[:3, 3] = (x, y, z)
    return t


def matrix_to_pose(t: np.ndarray) -> Pose:
    """Inverse of :func:`pose_to_matrix`, angles in (-180, 180]; ry in [-90, 90]."""
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got shape {t.shape}")
    r = t[:3, :3]
    # R = Rx Ry Rz gives r[0, 2] = sin(ry).
    sy = float(np.clip(r[0, 2], -1.0, 1.0))
    ry = math.asin(sy)
    if abs(sy) < 1.0 - 1e-9:
        rx = math.atan2(-r[1, 2], r[2, 2])
        rz = math.atan2(-r[0, 1], r[0, 0])
    else:  # gimbal lock: put the whole remaining rotation on rx
        rz = 0.0
        rx = math.atan2(r[2, 1], r[1, 1])
    return Pose(float(t[0, 3]), float(t[1, 3]), float(t[2, 3]),
                math.degrees(rx), math.degrees(ry), math.degrees(rz))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics with OpenCV's distortion model ``(k1, k2, p1, p2, k3)``.

    ``fx, fy, cx, cy`` are in pixels for an image of ``width`` x ``height``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    dist: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"CameraIntrinsics.{name} must be finite, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """(5,) float64 distortion coefficients, OpenCV order."""
        d = np.zeros(5)
        d[: len(self.dist)] = self.dist[:5]
        return d

    @classmethod
    def from_matrix(cls, k: np.ndarray, dist=None, *, width: int = 640, height: int = 480) -> CameraIntrinsics:
        k = np.asarray(k, dtype=float)
        d = tuple(float(v) for v in np.asarray(dist if dist is not None else np.zeros(5)).ravel()[:5])
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                   int(width), int(height), d)
