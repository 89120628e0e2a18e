"""Procedural textures of the simulated cell: object prints, the table, the chessboard.

Everything is generated here from seeds (nothing is downloaded). Object prints are
rich, high-contrast and non-repetitive (polygons, circles, line art, text glyphs and a
logo) so that scale-invariant detectors (SURF, SIFT) find many keypoints on an
object's top face; the table is deliberately low-contrast so it yields few.

Prints are made as a grey pattern and then *tinted* by multiplying with a colour, so
two tints of the same pattern (the paper's yellow and white clips) have the same grey
structure and are told apart only by colour.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = [
    "PX_PER_MM",
    "print_pattern",
    "plain_surface",
    "tint",
    "table_texture",
    "chessboard_texture",
    "build_pyramid",
]

#: Resolution of object prints and of the chessboard, texture pixels per millimetre.
PX_PER_MM = 8.0

_WORDS = ("GRIPSIGHT", "CLIP", "SAFE", "PICK", "NO.7", "LOT", "REF", "ISO", "HOLD",
          "A4X", "FLEX", "12V", "QC", "PASS", "KEEP", "ZONE", "MAX", "TYPE-B")
_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX,
          cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_PLAIN)


def _grey(rng: np.random.Generator, lo: int = 0, hi: int = 256) -> int:
    return int(rng.integers(lo, hi))


def _contrasting(rng: np.random.Generator, bg: int) -> int:
    """A grey level at least 70 levels away from ``bg``."""
    while True:
        g = _grey(rng, 10, 250)
        if abs(g - bg) >= 70:
            return g


@functools.lru_cache(maxsize=32)
def _print_pattern_cached(seed: int, width_px: int, height_px: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w, h = width_px, height_px
    px = PX_PER_MM
    bg = _grey(rng, 120, 190)
    img = np.full((h, w), bg, np.uint8)
    # A few large, soft background blocks so the print has structure at coarse scales.
    for _ in range(4):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        ax, ay = rng.uniform(0.15, 0.35) * w, rng.uniform(0.1, 0.3) * h
        cv2.ellipse(img, (int(cx), int(cy)), (int(ax), int(ay)), float(rng.uniform(0, 180)),
                    0, 360, _grey(rng, 90, 220), -1, cv2.LINE_AA)
    area_mm2 = (w / px) * (h / px)
    n = int(np.clip(area_mm2 / 40.0, 20, 400))  # density: about one element per 40 mm^2
    for _ in range(n):
        kind = rng.integers(0, 4)
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        size = rng.uniform(1.5, 7.0) * px
        col = _contrasting(rng, bg)
        if kind == 0:  # random polygon
            k = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            rad = size * rng.uniform(0.4, 1.0, k)
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)
            cv2.fillPoly(img, [np.round(pts).astype(np.int32)], col, cv2.LINE_AA)
        elif kind == 1:  # circle or ring
            thick = -1 if rng.random() < 0.5 else max(2, int(rng.uniform(0.3, 1.0) * px))
            cv2.circle(img, (int(cx), int(cy)), max(3, int(size * 0.6)), col, thick, cv2.LINE_AA)
        elif kind == 2:  # line art: a short random polyline
            k = int(rng.integers(2, 5))
            pts = np.cumsum(rng.normal(0, size, (k, 2)), 0) + (cx, cy)
            cv2.polylines(img, [np.round(pts).astype(np.int32)], False, col,
                          max(2, int(rng.uniform(0.3, 0.9) * px)), cv2.LINE_AA)
        else:  # text glyphs, horizontal or vertical
            word = _WORDS[int(rng.integers(len(_WORDS)))]
            if rng.random() < 0.5:
                word = f"{word}{int(rng.integers(10, 999))}"
            font = _FONTS[int(rng.integers(len(_FONTS)))]
            glyph_mm = rng.uniform(2.5, 6.0)
            scale = glyph_mm * px / 22.0  # Hershey glyphs are ~22 px high at scale 1
            thick = max(1, int(round(scale * 1.6)))
            if rng.random() < 0.3:
                t = np.ascontiguousarray(img.T)
                cv2.putText(t, word, (int(cy), int(cx)), font, scale, col, thick, cv2.LINE_AA)
                img = np.ascontiguousarray(t.T)
            else:
                cv2.putText(img, word, (int(cx), int(cy)), font, scale, col, thick, cv2.LINE_AA)
    # The logo: concentric rings with a triangle, in one corner, and a print border.
    r = int(min(w, h) * 0.16)
    c = (int(r * 1.3), int(r * 1.3))
    cv2.circle(img, c, r, 25, max(2, int(0.8 * px)), cv2.LINE_AA)
    cv2.circle(img, c, int(r * 0.6), 235, -1, cv2.LINE_AA)
    tri = np.array([[c[0], c[1] - r * 0.5], [c[0] - r * 0.45, c[1] + r * 0.3],
                    [c[0] + r * 0.45, c[1] + r * 0.3]])
    cv2.fillPoly(img, [np.round(tri).astype(np.int32)], 30, cv2.LINE_AA)
    b = max(2, int(0.6 * px))
    cv2.rectangle(img, (b, b), (w - 1 - b, h - 1 - b), 40, b, cv2.LINE_AA)
    img.setflags(write=False)
    return img


def print_pattern(seed: int, width_px: int, height_px: int) -> np.ndarray:
    """A rich grey print for an object's top face.

    Parameters
    ----------
    seed : int
        The same seed always gives the same print (prints are a product's artwork,
        not a property of a scene).
    width_px, height_px : int
        Size in texture pixels (use :data:`PX_PER_MM` per millimetre).

    Returns
    -------
    (height_px, width_px) uint8
        Read-only grey pattern; copy it before drawing on it.
    """
    if width_px < 16 or height_px < 16:
        raise ValueError(f"a print needs at least 16 x 16 px, got {width_px} x {height_px}")
    return _print_pattern_cached(int(seed), int(width_px), int(height_px))


@functools.lru_cache(maxsize=8)
def plain_surface(seed: int, width_px: int, height_px: int) -> np.ndarray:
    """A plain, unprinted face: grey 250 with a faint low-frequency mottle (+-2 levels),
    (height_px, width_px) uint8, read-only; tint it like a print."""
    rng = np.random.default_rng(seed)
    low = rng.normal(0, 1, (max(2, height_px // 60), max(2, width_px // 60))).astype(np.float32)
    low = cv2.resize(low, (width_px, height_px), interpolation=cv2.INTER_CUBIC)
    out = np.clip(250.0 + 1.5 * low, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


def tint(grey: np.ndarray, bgr: tuple[int, int, int]) -> np.ndarray:
    """Colour a grey pattern by multiplying it with a BGR colour.

    Parameters
    ----------
    grey : (H, W) uint8
        Grey pattern (not modified).
    bgr : tuple of 3 int
        Colour in 0..255 per channel; white (255, 255, 255) returns the grey pattern.

    Returns
    -------
    (H, W, 3) uint8
        ``out[..., c] = grey * bgr[c] / 255``.
    """
    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8:
        raise ValueError(f"grey must be (H, W) uint8, got {grey.shape} {grey.dtype}")
    col = np.asarray(bgr, dtype=np.float32).reshape(1, 1, 3) / 255.0
    if col.size != 3 or np.any(col < 0) or np.any(col > 1):
        raise ValueError(f"bgr must be three values in 0..255, got {bgr!r}")
    out = grey[..., None].astype(np.float32) * col
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=4)
def table_texture(seed: int, width_px: int, height_px: int) -> np.ndarray:
    """A low-contrast light-wood table surface with fine noise, (H, W, 3) uint8 BGR.

    Grain is stretched along the texture's x axis; amplitude is a few grey levels so
    that feature detectors find little on it.
    """
    rng = np.random.default_rng(seed)
    h, w = int(height_px), int(width_px)
    low = rng.normal(0, 1, (max(2, h // 40), max(2, w // 160))).astype(np.float32)
    low = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)
    grain = rng.normal(0, 1, (h, max(2, w // 12))).astype(np.float32)
    grain = cv2.GaussianBlur(cv2.resize(grain, (w, h), interpolation=cv2.INTER_LINEAR),
                             (0, 0), 0.8)
    fine = rng.normal(0, 1, (h, w)).astype(np.float32)
    shade = 4.0 * low + 3.0 * grain + 1.5 * fine
    base = np.array([168.0, 190.0, 205.0], np.float32)  # light wood, BGR
    out = base.reshape(1, 1, 3) + shade[..., None] * np.array([0.8, 0.9, 1.0], np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=4)
def chessboard_texture(inner_cols: int, inner_rows: int, square_px: int,
                       margin_px: int) -> np.ndarray:
    """A printed chessboard target, (H, W, 3) uint8 BGR.

    ``inner_cols x inner_rows`` inner corners means ``(inner_cols + 1) x (inner_rows + 1)``
    squares; the top-left square is black. A white margin of ``margin_px`` surrounds
    the squares (the quiet zone corner detectors need).
    """
    nx, ny = inner_cols + 1, inner_rows + 1
    w = nx * square_px + 2 * margin_px
    h = ny * square_px + 2 * margin_px
    out = np.full((h, w, 3), 235, np.uint8)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                y0, x0 = margin_px + j * square_px, margin_px + i * square_px
                out[y0:y0 + square_px, x0:x0 + square_px] = 25
    out.setflags(write=False)
    return out


def build_pyramid(texture: np.ndarray, *, min_size: int = 8) -> tuple[np.ndarray, ...]:
    """Mip-map levels of ``texture`` (level 0 is the texture itself), halving each step.

    Rendering picks the level whose pixels are about as large as the image's, which
    avoids aliasing when a fine print is seen from far away.
    """
    levels = [texture]
    while min(levels[-1].shape[:2]) >= 2 * min_size:
        levels.append(cv2.pyrDown(levels[-1]))
    return tuple(levels)
