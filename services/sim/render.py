"""The virtual eye-in-hand camera: renders the world as a distorted, noisy BGR image.

Every visible surface is a plane (the table, the chessboard sheet, object tops and
sides), so a face is drawn by mapping its texture through the plane-to-image
homography ``H = K' [r1 r2 t] S`` (Hartley & Zisserman, *Multiple View Geometry*,
2nd ed., sec. 8.1.1) with ``cv2.warpPerspective`` into an undistorted canvas slightly
larger than the image, composited with the face's projected outline as the mask, far
faces first (painter's order). Faces are clipped against a near plane in the camera
frame before projection, so surfaces behind or beside the camera are handled.

Lens distortion (OpenCV's radial-tangential model) is then applied with one
``cv2.remap``: for each distorted pixel the undistorted source pixel is found once per
intrinsics with ``cv2.undistortPoints`` (iterated to convergence). Finally sensor noise is added from a
precomputed Gaussian bank at a random offset. The clean (noise-free) frame is cached
and only re-noised while neither the camera nor the world changes.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.geometry import CameraIntrinsics, invert
from services.sim import textures
from services.sim.world import TABLE_EXTENT_MM, SceneObject, World

__all__ = ["Renderer", "project_point", "RenderError"]

_NEAR_MM = 5.0
_FLOOR_BGR = (70, 72, 75)
_SIDE_SHADE = 0.55  # side faces are this much darker than the top's mean colour


class RenderError(ValueError):
    """Bad input to the renderer (pose shape, non-finite values); says what arrived."""


def _check_pose(t: np.ndarray, what: str) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise RenderError(f"{what} must be a finite (4, 4) transform, got shape {t.shape}")
    return t


def project_point(intrinsics: CameraIntrinsics, T_base_cam: np.ndarray,
                  p_base) -> tuple[float, float]:
    """Pixel (u, v), with lens distortion, of a base-frame point.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
    T_base_cam : (4, 4) float64
        Camera pose in the base frame.
    p_base : (3,) array_like
        Point in the base frame, mm. Must lie in front of the camera.

    Returns
    -------
    (float, float)
        Image coordinates, OpenCV convention (pixel centres at integers).
    """
    t = _check_pose(T_base_cam, "T_base_cam")
    p = np.asarray(p_base, dtype=float).reshape(3)
    if not np.all(np.isfinite(p)):
        raise RenderError(f"p_base must be finite, got {p}")
    t_cam_base = invert(t)
    pc = t_cam_base[:3, :3] @ p + t_cam_base[:3, 3]
    if pc[2] <= 0:
        raise RenderError(f"point {p.tolist()} is behind the camera (z_cam = {pc[2]:.1f} mm)")
    uv, _ = cv2.projectPoints(pc.reshape(1, 1, 3), np.zeros(3), np.zeros(3),
                              intrinsics.matrix, intrinsics.dist_coeffs)
    return float(uv[0, 0, 0]), float(uv[0, 0, 1])


def _clip_near(poly_cam: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex (N, 3) polygon to z >= near."""
    out = []
    n = len(poly_cam)
    for k in range(n):
        a, b = poly_cam[k], poly_cam[(k + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


class Renderer:
    """Renders :class:`World` snapshots as seen by a camera.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        True intrinsics, distortion included.
    noise_sigma : float, optional
        Standard deviation of the additive Gaussian sensor noise, grey levels
        (0 disables noise).
    rng : numpy.random.Generator or int, optional
        Source of the noise (seeded for reproducible frames).
    """

    def __init__(self, intrinsics: CameraIntrinsics, *, noise_sigma: float = 2.0,
                 rng: np.random.Generator | int | None = None) -> None:
        if not isinstance(intrinsics, CameraIntrinsics):
            raise RenderError(f"intrinsics must be CameraIntrinsics, got {type(intrinsics).__name__}")
        if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
            raise RenderError(f"noise_sigma must be finite and >= 0, got {noise_sigma!r}")
        self.intrinsics = intrinsics
        self.noise_sigma = float(noise_sigma)
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._build_distortion_maps()
        self._build_noise_bank()
        self._pyramids: dict[int, tuple[np.ndarray, ...]] = {}
        self._side_colour: dict[int, tuple[np.ndarray, tuple[float, float, float]]] = {}
        self._cache_key: tuple | None = None
        self._cache_clean: np.ndarray | None = None

    # --- set-up ------------------------------------------------------------------------

    def _build_distortion_maps(self) -> None:
        intr = self.intrinsics
        w, h = intr.width, intr.height
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([uu.ravel(), vv.ravel()], 1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
        und = cv2.undistortPoints(pts, intr.matrix, intr.dist_coeffs, None, None, intr.matrix,
                                      crit).reshape(h, w, 2)
        # The undistorted canvas must contain every source pixel: pad it accordingly.
        pad_x = int(np.ceil(max(0.0, -und[..., 0].min(), und[..., 0].max() - (w - 1)))) + 2
        pad_y = int(np.ceil(max(0.0, -und[..., 1].min(), und[..., 1].max() - (h - 1)))) + 2
        self._pad = (pad_x, pad_y)
        self._canvas_size = (w + 2 * pad_x, h + 2 * pad_y)
        k = intr.matrix.copy()
        k[0, 2] += pad_x
        k[1, 2] += pad_y
        self._k_canvas = k
        mx = (und[..., 0] + pad_x).astype(np.float32)
        my = (und[..., 1] + pad_y).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)

    def _build_noise_bank(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        self._bank_pad = 64
        if self.noise_sigma <= 0:
            self._noise_pos = self._noise_neg = None
            return
        n = self._rng.normal(0.0, self.noise_sigma, (h + self._bank_pad, w + self._bank_pad, 3))
        n = np.clip(np.round(n), -255, 255)
        self._noise_pos = np.clip(n, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-n, 0, 255).astype(np.uint8)

    def _pyramid(self, tex: np.ndarray) -> tuple[np.ndarray, ...]:
        key = id(tex)
        pyr = self._pyramids.get(key)
        if pyr is None or pyr[0] is not tex:
            pyr = textures.build_pyramid(tex)
            self._pyramids[key] = pyr
        return pyr

    # --- drawing -----------------------------------------------------------------------

    def _project(self, pc: np.ndarray) -> np.ndarray:
        k = self._k_canvas
        return np.stack([k[0, 0] * pc[:, 0] / pc[:, 2] + k[0, 2],
                         k[1, 1] * pc[:, 1] / pc[:, 2] + k[1, 2]], 1)

    def _outline(self, t_cam_face: np.ndarray, w_mm: float, h_mm: float) -> np.ndarray | None:
        """Projected, near-clipped outline (N, 2) of a rectangle face, or None if unseen."""
        quad = np.array([[0, 0, 0], [w_mm, 0, 0], [w_mm, h_mm, 0], [0, h_mm, 0]], float)
        pc = quad @ t_cam_face[:3, :3].T + t_cam_face[:3, 3]
        # Back-face cull: the face's +z normal must point towards the camera.
        if np.dot(t_cam_face[:3, 2], t_cam_face[:3, 3]) >= 0:
            return None
        pc = _clip_near(pc, _NEAR_MM)
        if len(pc) < 3:
            return None
        uv = self._project(pc)
        cw, ch = self._canvas_size
        big = 4.0 * max(cw, ch)
        return np.clip(uv, -big, big)

    def _draw_textured(self, canvas: np.ndarray, t_cam_face: np.ndarray, w_mm: float,
                       h_mm: float, tex: np.ndarray, *, full_frame: bool = False) -> None:
        """Warp ``tex`` (covering ``w_mm x h_mm`` of the face's x-y plane) into ``canvas``."""
        uv = self._outline(t_cam_face, w_mm, h_mm)
        if uv is None:
            return
        cw, ch = self._canvas_size
        x0, y0 = np.floor(uv.min(0)).astype(int)
        x1, y1 = np.ceil(uv.max(0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cw), min(y1, ch)
        if x1 <= x0 or y1 <= y0:
            return
        pyr = self._pyramid(tex)
        tw = tex.shape[1]
        # Image pixels per texture pixel at the face centre picks the mip-map level.
        rt = t_cam_face[:3, :3]
        centre = rt @ np.array([w_mm / 2, h_mm / 2, 0.0]) + t_cam_face[:3, 3]
        if centre[2] > _NEAR_MM:
            scale = self._k_canvas[0, 0] / centre[2] * (w_mm / tw)
            level = int(np.clip(np.floor(np.log2(1.0 / max(scale, 1e-6))), 0, len(pyr) - 1))
        else:
            level = 0
        src = pyr[level]
        # Level-0 texel (i, j) covers [i, i+1) x [j, j+1): its centre is at (i + 0.5) * s0 mm.
        # cv2.pyrDown centres level-L texel i on level-0 texel 2^L i, hence the mapping
        # face = (2^L i + 0.5) * s0 (not (i + 0.5) * 2^L s0, which is off by a texel or more).
        s0x, s0y = w_mm / tw, h_mm / tex.shape[0]
        k = float(2 ** level)
        s = np.array([[k * s0x, 0, 0.5 * s0x], [0, k * s0y, 0.5 * s0y], [0, 0, 1]])
        h_img = self._k_canvas @ np.c_[rt[:, 0], rt[:, 1], t_cam_face[:3, 3]] @ s
        shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], float)
        h_roi = shift @ h_img
        roi = canvas[y0:y1, x0:x1]
        warped = cv2.warpPerspective(src, h_roi, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_REPLICATE)
        if full_frame:
            roi[...] = warped
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        pts = np.round((uv - (x0, y0)) * 16).astype(np.int32)
        cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_8, shift=4)
        cv2.copyTo(warped, mask, roi)

    def _draw_flat(self, canvas: np.ndarray, t_cam_face: np.ndarray, w_mm: float, h_mm: float,
                   colour: tuple[float, float, float]) -> None:
        uv = self._outline(t_cam_face, w_mm, h_mm)
        if uv is None:
            return
        pts = np.round(uv * 16).astype(np.int32)
        cv2.fillConvexPoly(canvas, pts, colour, cv2.LINE_AA, shift=4)

    def _table_fills_canvas(self, t_base_cam: np.ndarray) -> bool:
        """True when every canvas corner's ray meets the table top in front of the camera.

        Rays meeting the plane in front form a convex set, so the four corners decide
        for the whole canvas; then the table warp alone fills it and needs no mask.
        """
        x0, x1, y0, y1 = TABLE_EXTENT_MM
        cw, ch = self._canvas_size
        corners = np.array([[0, 0, 1], [cw - 1, 0, 1], [cw - 1, ch - 1, 1], [0, ch - 1, 1]], float)
        rays = corners @ np.linalg.inv(self._k_canvas).T @ t_base_cam[:3, :3].T
        cz = t_base_cam[2, 3]
        if cz <= 0 or not np.all(rays[:, 2] < 0):
            return False
        hit = t_base_cam[:3, 3] + (-cz / rays[:, 2])[:, None] * rays
        return bool(np.all((hit[:, 0] > x0) & (hit[:, 0] < x1)
                           & (hit[:, 1] > y0) & (hit[:, 1] < y1)))

    def _draw_table(self, canvas: np.ndarray, world: World, t_cam_base: np.ndarray,
                    full: bool) -> None:
        x0, x1, y0, y1 = TABLE_EXTENT_MM
        face = np.eye(4)
        face[:3, 3] = (x0, y0, 0.0)
        self._draw_textured(canvas, t_cam_base @ face, x1 - x0, y1 - y0, world.table_texture,
                            full_frame=full)

    def _side_colour_of(self, obj: SceneObject) -> tuple[float, float, float]:
        hit = self._side_colour.get(id(obj.texture))
        if hit is None or hit[0] is not obj.texture:
            m = obj.texture.reshape(-1, 3).mean(0) * _SIDE_SHADE
            hit = (obj.texture, (float(m[0]), float(m[1]), float(m[2])))
            self._side_colour[id(obj.texture)] = hit
        return hit[1]

    def _draw_object(self, canvas: np.ndarray, world: World, obj: SceneObject,
                     t_cam_base: np.ndarray) -> None:
        t_base_obj = world.object_matrix(obj)
        t_cam_obj = t_cam_base @ t_base_obj
        hw, hl, h = obj.width_mm / 2, obj.length_mm / 2, obj.height_mm
        col = self._side_colour_of(obj)
        if h > 0.5:
            # Four sides: each face frame has x along the edge and y up, z outward.
            sides = (((-hw, -hl), (1, 0), 2 * hw), ((hw, -hl), (0, 1), 2 * hl),
                     ((hw, hl), (-1, 0), 2 * hw), ((-hw, hl), (0, -1), 2 * hl))
            for (ox, oy), (ex, ey), length in sides:
                f = np.eye(4)
                f[:3, 0] = (ex, ey, 0.0)
                f[:3, 1] = (0.0, 0.0, 1.0)
                f[:3, 2] = (ey, -ex, 0.0)  # x cross y: the outward normal
                f[:3, 3] = (ox, oy, 0.0)
                self._draw_flat(canvas, t_cam_obj @ f, length, h, col)
        top = np.eye(4)
        top[:3, 3] = (-hw, -hl, h)
        self._draw_textured(canvas, t_cam_obj @ top, obj.width_mm, obj.length_mm, obj.texture)

    def _draw_chessboard(self, canvas: np.ndarray, world: World, t_cam_base: np.ndarray) -> None:
        cb = world.chessboard
        w, h = cb.size_mm
        face = cb.T_base_face()
        face[2, 3] = 0.1  # printed sheet just above the table
        self._draw_textured(canvas, t_cam_base @ face, w, h, cb.texture())

    # --- public ------------------------------------------------------------------------

    def render_clean(self, world: World, T_base_cam: np.ndarray) -> np.ndarray:
        """The noise-free, distorted frame, (H, W, 3) uint8 BGR (cached; read-only)."""
        t_base_cam = _check_pose(T_base_cam, "T_base_cam")
        if not isinstance(world, World):
            raise RenderError(f"world must be a World, got {type(world).__name__}")
        held = [world.object_matrix(o).tobytes() for o in world.held_objects()]
        key = (world.uid, world.version, world.mode, t_base_cam.tobytes(), tuple(held))
        if key == self._cache_key and self._cache_clean is not None:
            return self._cache_clean
        t_cam_base = invert(t_base_cam)
        cw, ch = self._canvas_size
        canvas = np.empty((ch, cw, 3), np.uint8)
        full = self._table_fills_canvas(t_base_cam)
        if not full:
            canvas[...] = _FLOOR_BGR
        self._draw_table(canvas, world, t_cam_base, full)
        if world.mode == "calibration":
            self._draw_chessboard(canvas, world, t_cam_base)
        cam = t_base_cam[:3, 3]
        objs = world.visible_objects()
        depth = [np.linalg.norm(world.object_matrix(o)[:3, 3] + (0, 0, o.height_mm / 2) - cam)
                 for o in objs]
        for i in np.argsort(depth)[::-1]:
            self._draw_object(canvas, world, objs[int(i)], t_cam_base)
        out = cv2.remap(canvas, self._map1, self._map2, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=_FLOOR_BGR)
        out.setflags(write=False)
        self._cache_key, self._cache_clean = key, out
        return out

    def render(self, world: World, T_base_cam: np.ndarray, *,
               gains: np.ndarray | None = None) -> np.ndarray:
        """One camera frame of ``world`` seen from ``T_base_cam``.

        Parameters
        ----------
        world : World
            The scene (not modified).
        T_base_cam : (4, 4) float64
            Camera pose in the base frame (OpenCV camera axes).
        gains : (3,) float, keyword-only, optional
            Per-channel B, G, R gains of the light and the camera's exposure and white
            balance (:meth:`services.sim.light.Light.gains_at`), applied before the
            sensor noise and clipped to 0-255 like a sensor's output; None = 1.

        Returns
        -------
        (H, W, 3) uint8
            BGR image, lens-distorted, with sensor noise; a new array each call.
        """
        clean = self.render_clean(world, T_base_cam)
        if gains is not None:
            g = np.asarray(gains, dtype=np.float64).reshape(-1)
            if g.shape != (3,) or not np.all(np.isfinite(g)) or np.any(g < 0):
                raise RenderError(f"gains must be three finite non-negative numbers, got "
                                  f"{gains!r}")
            if not np.all(g == 1.0):
                clean = cv2.transform(clean, np.diag(g).astype(np.float32))
        if self._noise_pos is None:
            return clean.copy()
        h, w = clean.shape[:2]
        dy, dx = self._rng.integers(0, self._bank_pad, 2)
        out = cv2.add(clean, self._noise_pos[dy:dy + h, dx:dx + w])
        return cv2.subtract(out, self._noise_neg[dy:dy + h, dx:dx + w])
