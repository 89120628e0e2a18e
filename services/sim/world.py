"""The simulated cell's world: table, objects, chessboard target and the camera constants.

Frames and units
----------------
* Base frame: the robot base at the origin, z up, the table top at z = 0. Millimetres
  and degrees throughout.
* Flange: the robot pose ``(x, y, z, rx, ry, rz)`` (see :mod:`services.geometry`).
  Home is :data:`HOME_POSE`, flange (450, 0, 400, 180, 0, 0): its z axis points down.
* Gripper: the finger-tip centre (the TCP) is :data:`GRIPPER_TCP_MM` along the
  flange's +z axis; the two fingers close along the flange's **x** axis; the maximum
  opening is :data:`GRIPPER_MAX_OPENING_MM`.
* Camera: OpenCV frame (x right, y down, z forward) with ``T_base_cam = T_base_flange
  @ DEFAULT_MOUNT``. :data:`DEFAULT_MOUNT` is the *true* hand-eye transform: vision
  code must not use it (hand-eye calibration recovers it); only tests and
  benchmarks compare against it.
* An object's frame: origin at the centre of its bottom face, x along its short side
  (``width_mm``), y along its long side (``length_mm``), z up; on the table its pose
  is ``(x, y, z, yaw_deg)`` with yaw a rotation about base z.

Modes: in ``"objects"`` mode the objects are on the table and the chessboard is
hidden; in ``"calibration"`` mode (``show_chessboard(True)``) the chessboard is shown
and the objects are hidden.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from services.geometry import CameraIntrinsics, Pose, invert, pose_to_matrix, rot_z
from services.sim import textures

__all__ = [
    "HOME_POSE",
    "DEFAULT_MOUNT",
    "GRIPPER_TCP_MM",
    "GRIPPER_MAX_OPENING_MM",
    "TABLE_EXTENT_MM",
    "VIEW_MARGIN_PX",
    "default_intrinsics",
    "camera_pose",
    "home_camera_pose",
    "SceneObject",
    "Chessboard",
    "World",
    "WorldError",
    "PLAIN_BLOCKS",
]

HOME_POSE = Pose(450.0, 0.0, 400.0, 180.0, 0.0, 0.0)
DEFAULT_MOUNT = pose_to_matrix(Pose(0.0, -55.0, 30.0, 1.5, -1.0, 90.0))
DEFAULT_MOUNT.setflags(write=False)
GRIPPER_TCP_MM = 140.0
GRIPPER_MAX_OPENING_MM = 85.0
#: The table top rectangle in the base frame: (x_min, x_max, y_min, y_max), mm.
TABLE_EXTENT_MM = (100.0, 1000.0, -500.0, 500.0)
#: Objects of ``World.random`` lie this many pixels inside the home view, at least.
VIEW_MARGIN_PX = 15.0
#: Required gap between two objects' footprints in ``World.random``, mm.
MIN_GAP_MM = 10.0

MODES = ("objects", "calibration")
#: Scene layouts of ``World.random``: the paper's scene; the same with the yellow clip
#: near the image border of the home view (side or corner by seed); four yellow clips
#: and the white clip (no distractors).
LAYOUTS = ("paper", "border", "yellow4")
#: In the "border" layout the yellow clip's outline comes this close to the border(s).
BORDER_BAND_PX = (VIEW_MARGIN_PX, 60.0)
#: The borders of the "border" layout, chosen by ``seed % 8``.
BORDER_SIDES = ("left", "right", "top", "bottom", "top left", "top right", "bottom left",
                "bottom right")
_WORLD_IDS = itertools.count(1)


class WorldError(ValueError):
    """A request the world cannot honour (unknown object, bad value); says what arrived."""


def default_intrinsics() -> CameraIntrinsics:
    """The simulated camera's true intrinsics (640 x 480, mild barrel distortion)."""
    return CameraIntrinsics(fx=812.0, fy=810.0, cx=323.5, cy=236.8, width=640, height=480,
                            dist=(-0.08, 0.02, 0.0, 0.0, 0.0))


def camera_pose(flange: Pose | np.ndarray, mount: np.ndarray = DEFAULT_MOUNT) -> np.ndarray:
    """(4, 4) true ``T_base_cam`` for a flange pose (a :class:`Pose` or a (4, 4) matrix).

    For rendering and ground truth only: vision code must not know ``mount``.
    """
    t = pose_to_matrix(flange) if isinstance(flange, Pose) else np.asarray(flange, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"flange must be a Pose or a (4, 4) transform, got shape {t.shape}")
    return t @ np.asarray(mount, dtype=float)


def home_camera_pose(mount: np.ndarray = DEFAULT_MOUNT) -> np.ndarray:
    """(4, 4) ``T_base_cam`` with the flange at :data:`HOME_POSE`."""
    return camera_pose(HOME_POSE, mount)


# --- catalogue: product artwork is fixed per kind of object, positions vary per scene ----

@dataclass(frozen=True)
class _Kind:
    name: str
    colour: str
    bgr: tuple[int, int, int]
    size_mm: tuple[float, float, float]  # width (short), length (long), height
    print_seed: int


_CLIP_SIZE = (32.0, 64.0, 12.0)
_CLIP_PRINT_SEED = 1001
_CLIPS = (
    _Kind("yellow_clip", "yellow", (40, 215, 240), _CLIP_SIZE, _CLIP_PRINT_SEED),
    _Kind("white_clip", "white", (238, 238, 238), _CLIP_SIZE, _CLIP_PRINT_SEED),
)
_DISTRACTORS = (
    _Kind("blue_box", "blue", (200, 100, 35), (44.0, 58.0, 28.0), 2002),
    _Kind("red_card", "red", (45, 45, 205), (48.0, 76.0, 3.0), 3003),
    _Kind("green_tag", "green", (70, 175, 60), (30.0, 46.0, 6.0), 4004),
    _Kind("orange_puck", "orange", (30, 135, 245), (40.0, 40.0, 15.0), 5005),
    _Kind("purple_block", "purple", (150, 60, 125), (36.0, 50.0, 20.0), 6006),
    _Kind("cyan_strip", "cyan", (205, 200, 45), (24.0, 80.0, 4.0), 7007),
)
#: Texture-poor objects: one flat colour with a faint mottle (print_seed seeds it), no
#: print, so feature detectors find almost nothing on them. Low, so that their side
#: faces (the same hue, darker) add little to their outline seen from above. In a
#: scene only when asked (``World.random(..., plain_blocks=True)``, ``gripsight sim
#: --plain-blocks``): adding them to the default scenes would move other objects.
_PLAIN = (
    _Kind("plain_block", "magenta", (120, 35, 165), (36.0, 56.0, 12.0), 8008),
    _Kind("plain_white_block", "white", (232, 234, 235), (44.0, 44.0, 12.0), 9009),
)
#: Names of the plain (texture-poor) objects.
PLAIN_BLOCKS = tuple(k.name for k in _PLAIN)


@functools.lru_cache(maxsize=16)
def _texture_for(kind: _Kind) -> np.ndarray:
    """The kind's tinted print (cached and read-only: every scene shares it)."""
    w, l_, _ = kind.size_mm
    size = (int(round(w * textures.PX_PER_MM)), int(round(l_ * textures.PX_PER_MM)))
    if kind in _PLAIN:
        tex = textures.tint(textures.plain_surface(kind.print_seed, *size), kind.bgr)
        tex.setflags(write=False)
        return tex
    grey = textures.print_pattern(kind.print_seed, *size)
    tex = textures.tint(grey, kind.bgr)
    tex.setflags(write=False)
    return tex


@dataclass(eq=False)
class SceneObject:
    """A box-shaped object with a printed top face.

    ``texture`` is (H, W, 3) uint8 BGR covering the top face: texture x runs along
    the object's x (``width_mm``), texture y along its y (``length_mm``). While
    ``held``, the pose is ``T_flange_obj`` relative to the flange and ``x, y, z,
    yaw_deg`` are not used.
    """

    name: str
    colour: str
    width_mm: float
    length_mm: float
    height_mm: float
    x: float
    y: float
    z: float = 0.0
    yaw_deg: float = 0.0
    texture: np.ndarray = field(default_factory=lambda: np.full((16, 16, 3), 128, np.uint8),
                                repr=False)
    held: bool = False
    T_flange_obj: np.ndarray | None = field(default=None, repr=False)

    def table_matrix(self) -> np.ndarray:
        """(4, 4) ``T_base_obj`` from the table pose (x, y, z, yaw)."""
        t = np.eye(4)
        t[:3, :3] = rot_z(self.yaw_deg)
        t[:3, 3] = (self.x, self.y, self.z)
        return t

    def footprint(self, *, grow_mm: float = 0.0) -> np.ndarray:
        """(4, 2) float64 corners of the table footprint in base x, y, grown by ``grow_mm``."""
        hw, hl = self.width_mm / 2 + grow_mm, self.length_mm / 2 + grow_mm
        local = np.array([[-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl]])
        r = rot_z(self.yaw_deg)[:2, :2]
        return local @ r.T + (self.x, self.y)

    def box_corners(self) -> np.ndarray:
        """(8, 3) corners in the object frame: bottom four, then top four."""
        hw, hl, h = self.width_mm / 2, self.length_mm / 2, self.height_mm
        xy = np.array([[-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl]])
        return np.vstack([np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, h)]])


@dataclass(eq=False)
class Chessboard:
    """The printed calibration target lying on the table.

    Its frame (``T_base_board``) has its origin at the first inner corner, x along the
    ``inner_cols`` direction, y along the ``inner_rows`` direction, z up (out of the
    table). :meth:`object_points` gives the inner corners in that frame in OpenCV's
    row-major order.
    """

    inner_cols: int = 9
    inner_rows: int = 6
    square_mm: float = 25.0
    margin_mm: float = 12.5
    x: float = 0.0  # board centre on the table, base frame
    y: float = 0.0
    yaw_deg: float = 90.0  # board x axis along base +y: the long side across the image

    @property
    def size_mm(self) -> tuple[float, float]:
        """(along board x, along board y) outer size including the margin."""
        return ((self.inner_cols + 1) * self.square_mm + 2 * self.margin_mm,
                (self.inner_rows + 1) * self.square_mm + 2 * self.margin_mm)

    def T_base_board(self) -> np.ndarray:
        """(4, 4) pose of the board frame (origin at inner corner (0, 0))."""
        t = np.eye(4)
        t[:3, :3] = rot_z(self.yaw_deg)
        half = np.array([(self.inner_cols - 1) * self.square_mm / 2,
                         (self.inner_rows - 1) * self.square_mm / 2, 0.0])
        t[:3, 3] = np.array([self.x, self.y, 0.0]) - t[:3, :3] @ half
        return t

    def T_base_face(self) -> np.ndarray:
        """(4, 4) pose of the printed sheet's corner (texture pixel (0, 0))."""
        off = translation_xy(-(self.square_mm + self.margin_mm), -(self.square_mm + self.margin_mm))
        return self.T_base_board() @ off

    def object_points(self) -> np.ndarray:
        """(inner_rows * inner_cols, 3) float64 inner corners in the board frame, mm."""
        j, i = np.mgrid[0:self.inner_rows, 0:self.inner_cols]
        return np.c_[i.ravel() * self.square_mm, j.ravel() * self.square_mm,
                     np.zeros(i.size)].astype(float)

    def corners_base(self) -> np.ndarray:
        """(N, 3) inner corners in the base frame."""
        t = self.T_base_board()
        return self.object_points() @ t[:3, :3].T + t[:3, 3]

    def texture(self) -> np.ndarray:
        """(H, W, 3) uint8 print at :data:`textures.PX_PER_MM`."""
        sq = int(round(self.square_mm * textures.PX_PER_MM))
        mg = int(round(self.margin_mm * textures.PX_PER_MM))
        return textures.chessboard_texture(self.inner_cols, self.inner_rows, sq, mg)

    def truth(self) -> dict:
        return {"inner_cols": self.inner_cols, "inner_rows": self.inner_rows,
                "square_mm": self.square_mm, "margin_mm": self.margin_mm,
                "x": self.x, "y": self.y, "yaw_deg": self.yaw_deg,
                "T_base_board": self.T_base_board().tolist()}


def translation_xy(x: float, y: float) -> np.ndarray:
    t = np.eye(4)
    t[:2, 3] = (x, y)
    return t


def _view_centre_on_table(intr: CameraIntrinsics) -> tuple[float, float]:
    """Where the home camera's principal ray meets the table (z = 0)."""
    t = home_camera_pose()
    d = t[:3, :3] @ np.array([0.0, 0.0, 1.0])
    s = -t[2, 3] / d[2]
    p = t[:3, 3] + s * d
    return float(p[0]), float(p[1])


def _box_corners_batch(w: float, l_: float, h: float, x: np.ndarray, y: np.ndarray,
                       yaw_deg: np.ndarray) -> np.ndarray:
    """(K, 8, 3) base-frame box corners of K candidate table poses."""
    hw, hl = w / 2, l_ / 2
    local = np.array([[-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl]] * 2)
    z = np.r_[np.zeros(4), np.full(4, h)]
    c, s_ = np.cos(np.radians(yaw_deg))[:, None], np.sin(np.radians(yaw_deg))[:, None]
    bx = x[:, None] + c * local[:, 0] - s_ * local[:, 1]
    by = y[:, None] + s_ * local[:, 0] + c * local[:, 1]
    return np.stack([bx, by, np.broadcast_to(z, bx.shape)], axis=2)


def _in_home_view(corners: np.ndarray, intr: CameraIntrinsics, t_cam_base: np.ndarray,
                  margin_px: float) -> np.ndarray:
    """(K,) bool: all corners of each (K, 8, 3) box project inside the undistorted home
    image with ``margin_px`` to spare."""
    pc = corners @ t_cam_base[:3, :3].T + t_cam_base[:3, 3]
    zc = np.maximum(pc[..., 2], 1e-9)
    u = intr.fx * pc[..., 0] / zc + intr.cx
    v = intr.fy * pc[..., 1] / zc + intr.cy
    ok = (pc[..., 2] > 1.0) & (u >= margin_px) & (u <= intr.width - 1 - margin_px)
    ok &= (v >= margin_px) & (v <= intr.height - 1 - margin_px)
    return ok.all(axis=1)


def _image_extent(corners: np.ndarray, intr: CameraIntrinsics,
                  t_cam_base: np.ndarray) -> np.ndarray:
    """(K, 4) min u, max u, min v, max v of each (K, 8, 3) box in the distorted image."""
    pc = corners @ t_cam_base[:3, :3].T + t_cam_base[:3, 3]
    zc = np.maximum(pc[..., 2], 1e-9)
    x, y = pc[..., 0] / zc, pc[..., 1] / zc
    k = list(intr.dist) + [0.0] * 5
    r2 = x * x + y * y
    radial = 1 + k[0] * r2 + k[1] * r2 * r2 + k[4] * r2 ** 3
    xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x)
    yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y
    u, v = intr.fx * xd + intr.cx, intr.fy * yd + intr.cy
    return np.stack([u.min(1), u.max(1), v.min(1), v.max(1)], axis=1)


def _near_border(corners: np.ndarray, intr: CameraIntrinsics, t_cam_base: np.ndarray,
                 side: str) -> np.ndarray:
    """(K,) bool: each box's outline lies within :data:`BORDER_BAND_PX` of the named
    border(s) (and no closer than its lower end to any border)."""
    e = _image_extent(corners, intr, t_cam_base)
    w, h = intr.width - 1, intr.height - 1
    gaps = {"left": e[:, 0], "right": w - e[:, 1], "top": e[:, 2], "bottom": h - e[:, 3]}
    lo, hi = BORDER_BAND_PX
    ok = np.ones(len(e), bool)
    for g in gaps.values():
        ok &= g >= lo
    for name in side.split():
        ok &= gaps[name] <= hi
    return ok


def _overlaps(cands: np.ndarray, other: np.ndarray) -> np.ndarray:
    """(K,) bool: separating-axis test of K convex (K, 4, 2) quads against one (4, 2) quad."""
    hit = np.ones(len(cands), bool)
    edges = [cands[:, (k + 1) % 4] - cands[:, k] for k in range(4)]
    edges += [np.broadcast_to(other[(k + 1) % 4] - other[k], cands[:, 0].shape) for k in range(4)]
    for e in edges:
        n = np.stack([-e[:, 1], e[:, 0]], axis=1)  # (K, 2)
        pa = np.einsum("kij,kj->ki", cands, n)
        pb = other @ n.T  # (4, K)
        hit &= ~((pa.max(1) < pb.min(0)) | (pb.max(0) < pa.min(1)))
    return hit


class World:
    """Everything the simulated camera can see, plus the gripper's hold on objects.

    Not thread-safe by itself: the :class:`services.sim.cell.Cell` guards it with one
    lock, and renders from a :meth:`copy`.

    Attributes
    ----------
    objects : list of SceneObject
    chessboard : Chessboard
    mode : {"objects", "calibration"}
    T_base_flange : (4, 4) float64
        The robot's current flange pose; held objects move with it.
    version : int
        Incremented on every change that alters the view, so renders can be cached.
    uid : int
        Identity of the scene, shared by its copies (``(uid, version)`` names a state).
    """

    def __init__(self, objects: list[SceneObject], *, chessboard: Chessboard | None = None,
                 seed: int = 0) -> None:
        self.objects = list(objects)
        cx, cy = _view_centre_on_table(default_intrinsics())
        self.chessboard = chessboard or Chessboard(x=round(cx, 1), y=round(cy, 1))
        self.mode = "objects"
        self.seed = seed
        self.T_base_flange = pose_to_matrix(HOME_POSE)
        self.version = 0
        self.uid = next(_WORLD_IDS)  # copies share it; a new scene gets a new one
        ext = TABLE_EXTENT_MM
        self.table_texture = textures.table_texture(
            12345, int(ext[1] - ext[0]), int(ext[3] - ext[2]))

    # --- construction ------------------------------------------------------------------

    @classmethod
    def random(cls, seed: int, *, n_distractors: int = 3, layout: str = "paper",
               plain_blocks: bool = False) -> World:
        """The paper's scene: a yellow and a white clip plus ``n_distractors`` others,
        and with ``plain_blocks`` the texture-poor blocks (:data:`PLAIN_BLOCKS`) too.

        Positions and yaws (0-360 deg) are drawn from ``seed`` (deterministic); all
        objects lie fully inside the home view with a margin of
        :data:`VIEW_MARGIN_PX` px and their footprints are at least
        :data:`MIN_GAP_MM` apart.

        ``layout`` (:data:`LAYOUTS`): ``"paper"`` as above; ``"border"`` the same, but
        the yellow clip's outline lies within :data:`BORDER_BAND_PX` of the home image's
        border ``BORDER_SIDES[seed % 8]`` (a side, or both sides of a corner);
        ``"yellow4"`` four yellow clips (``yellow_clip``, ``yellow_clip_2`` ... ``_4``)
        and the white clip, no distractors.
        """
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            raise WorldError(f"seed must be an integer, got {seed!r}")
        if not 0 <= n_distractors <= len(_DISTRACTORS):
            raise WorldError(f"n_distractors must be 0..{len(_DISTRACTORS)}, got {n_distractors!r}")
        if layout not in LAYOUTS:
            raise WorldError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        kinds = list(_CLIPS) + list(_DISTRACTORS[:n_distractors])
        side = BORDER_SIDES[int(seed) % len(BORDER_SIDES)] if layout == "border" else None
        if layout == "yellow4":
            y = _CLIPS[0]
            kinds = [y] + [dataclasses.replace(y, name=f"{y.name}_{i}") for i in (2, 3, 4)]
            kinds.append(_CLIPS[1])
        rng = np.random.default_rng(int(seed))
        intr = default_intrinsics()
        t_cam_base = invert(home_camera_pose())
        cx, cy = _view_centre_on_table(intr)
        # Half the footprint of the home view on the table, a bound for sampling.
        half_u, half_v = 150.0, 115.0
        batch = 64

        def near_border(boxes):
            return _near_border(boxes, intr, t_cam_base, side)

        def place(kind: _Kind, placed: list, rng, batch: int = batch, tries: int = 8,
                  want=None) -> bool:
            w, l_, h = kind.size_mm
            for _try in range(tries):
                # image v runs along base x, image u along base y
                x = cx + rng.uniform(-half_v, half_v, batch)
                y = cy + rng.uniform(-half_u, half_u, batch)
                yaw = rng.uniform(0.0, 360.0, batch)
                boxes = _box_corners_batch(w, l_, h, x, y, yaw)
                ok = _in_home_view(boxes, intr, t_cam_base, VIEW_MARGIN_PX)
                if want is not None:
                    ok &= want(boxes)
                g = MIN_GAP_MM / 2
                cand = np.flatnonzero(ok)  # the first candidate clear of all others wins
                grown = _box_corners_batch(w + 2 * g, l_ + 2 * g, 0.0, x[cand], y[cand],
                                           yaw[cand])[:, :4, :2]
                for o in placed:
                    if not len(cand):
                        break
                    clear = ~_overlaps(grown, o.footprint(grow_mm=g))
                    cand, grown = cand[clear], grown[clear]
                if len(cand):
                    i = int(cand[0])
                    placed.append(cls._make(kind, float(x[i]), float(y[i]), float(yaw[i])))
                    return True
            return False

        for _attempt in range(50):
            placed: list[SceneObject] = []
            if not all(place(kind, placed, rng,
                             want=near_border if side is not None and kind is _CLIPS[0]
                             else None)
                       for kind in kinds):
                continue
            if not plain_blocks:
                return cls(placed, seed=int(seed))
            # the plain blocks are laid around the scene the seed gives without them (their
            # own random stream), so the other objects keep their places
            extra = np.random.default_rng([int(seed), 12])
            for _more in range(3):
                scene = list(placed)
                # many candidates, few rounds: the view is crowded by now
                if all(place(kind, scene, extra, 4096, 4) for kind in _PLAIN):
                    return cls(scene, seed=int(seed))
        raise WorldError(f"could not place {len(kinds) + 2 * plain_blocks} objects for seed "
                         f"{seed}")

    @staticmethod
    def _make(kind: _Kind, x: float, y: float, yaw: float) -> SceneObject:
        w, l_, h = kind.size_mm
        return SceneObject(kind.name, kind.colour, w, l_, h, x, y, 0.0, yaw,
                           texture=_texture_for(kind))

    def copy(self) -> World:
        """A snapshot: new object records, shared (read-only) textures."""
        out = World.__new__(World)
        out.__dict__.update(self.__dict__)
        out.objects = [dataclasses.replace(o) for o in self.objects]
        out.T_base_flange = self.T_base_flange.copy()
        return out

    # --- queries -----------------------------------------------------------------------

    def get(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise WorldError(f"no object named {name!r}; have {[o.name for o in self.objects]}")

    def object_matrix(self, obj: SceneObject) -> np.ndarray:
        """(4, 4) current ``T_base_obj`` (follows the flange while held)."""
        if obj.held and obj.T_flange_obj is not None:
            return self.T_base_flange @ obj.T_flange_obj
        return obj.table_matrix()

    def visible_objects(self) -> list[SceneObject]:
        """Objects drawn in the current mode (none in calibration mode)."""
        return [] if self.mode == "calibration" else list(self.objects)

    def truth_objects(self) -> list[dict]:
        out = []
        for o in self.objects:
            t = self.object_matrix(o)
            out.append({"name": o.name, "colour": o.colour, "x": float(t[0, 3]),
                        "y": float(t[1, 3]), "z": float(t[2, 3]),
                        "yaw_deg": float(math.degrees(math.atan2(t[1, 0], t[0, 0])) % 360.0),
                        "width_mm": o.width_mm, "length_mm": o.length_mm,
                        "height_mm": o.height_mm, "held": o.held})
        return out

    # --- changes -----------------------------------------------------------------------

    def touch(self) -> None:
        """Mark the view as changed (call after editing objects' fields directly)."""
        self.version += 1

    _changed = touch

    def set_flange(self, t_base_flange: np.ndarray) -> None:
        t = np.asarray(t_base_flange, dtype=float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise WorldError(f"flange pose must be a finite (4, 4) transform, got {t.shape}")
        self.T_base_flange = t.copy()
        if any(o.held for o in self.objects):
            self._changed()

    def show_chessboard(self, show: bool) -> None:
        """Switch to ``"calibration"`` mode (board shown, objects hidden) or back."""
        self.set_mode("calibration" if show else "objects")

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise WorldError(f"mode must be one of {MODES}, got {mode!r}")
        if mode != self.mode:
            self.mode = mode
            self._changed()

    def place(self, name: str, x: float, y: float, yaw_deg: float | None = None) -> None:
        """Put an object on the table at (x, y) (and yaw), releasing it if held."""
        vals = [x, y] + ([] if yaw_deg is None else [yaw_deg])
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in vals):
            raise WorldError(f"place needs finite numbers, got x={x!r} y={y!r} yaw={yaw_deg!r}")
        o = self.get(name)
        o.held, o.T_flange_obj = False, None
        o.x, o.y, o.z = float(x), float(y), 0.0
        if yaw_deg is not None:
            o.yaw_deg = float(yaw_deg) % 360.0
        self._changed()

    def remove(self, name: str) -> None:
        self.objects.remove(self.get(name))
        self._changed()

    def grasp(self, name: str) -> None:
        """Attach an object to the flange where it is now."""
        o = self.get(name)
        if not o.held:
            o.T_flange_obj = invert(self.T_base_flange) @ o.table_matrix()
            o.held = True
            self._changed()

    def release(self, name: str) -> None:
        """Let go: the object drops straight down onto the table, keeping x, y and yaw."""
        o = self.get(name)
        if o.held:
            t = self.object_matrix(o)
            o.x, o.y, o.z = float(t[0, 3]), float(t[1, 3]), 0.0
            o.yaw_deg = math.degrees(math.atan2(t[1, 0], t[0, 0])) % 360.0
            o.held, o.T_flange_obj = False, None
            self._changed()

    def held_objects(self) -> list[SceneObject]:
        return [o for o in self.objects if o.held]
