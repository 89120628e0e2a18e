"""Synthetic scenes for the identification tests: a printed patch (grey pattern tinted
yellow or white, like the simulator's clips) pasted on a low-contrast table at known
positions and rotations, so that centres and angles have exact ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np

YELLOW = (40, 215, 240)
WHITE = (238, 238, 238)


def print_pattern(seed: int, w: int = 150, h: int = 80) -> np.ndarray:
    """(h, w) uint8 grey print: shapes, lines and glyphs, non-repetitive."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 170, np.uint8)
    for _ in range(14):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        g = int(rng.choice([20, 60, 230, 250]))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.circle(img, c, int(rng.integers(3, 12)), g, -1, cv2.LINE_AA)
        elif kind == 1:
            d = rng.integers(4, 18, 2)
            cv2.rectangle(img, c, (c[0] + int(d[0]), c[1] + int(d[1])), g, -1)
        else:
            e = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.line(img, c, e, g, 2, cv2.LINE_AA)
    for k, word in enumerate(("GRIP", "7Q", "AXB")):
        cv2.putText(img, word, (int(rng.integers(2, w - 40)), 20 + 25 * k),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6, 30, 2, cv2.LINE_AA)
    return img


def tint(grey: np.ndarray, bgr) -> np.ndarray:
    """Multiply a grey print by a colour: same structure, different hue/saturation."""
    return (grey[..., None].astype(np.float32) / 255.0 * np.array(bgr, np.float32)).round() \
        .clip(0, 255).astype(np.uint8)


def table(shape=(480, 640), *, seed: int = 0) -> np.ndarray:
    """(H, W, 3) beige, low-contrast background."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(0, 6, shape).astype(np.float32), (0, 0), 3)
    base = np.array([180, 196, 210], np.float32)
    return (base + noise[..., None]).clip(0, 255).astype(np.uint8)


def paste(frame: np.ndarray, patch: np.ndarray, centre, angle_deg: float,
          scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Paste ``patch`` rotated by ``angle_deg`` (clockwise on screen: the patch's x axis
    goes to (cos a, sin a) in image coordinates) with its centre at ``centre``.

    Returns the new frame and the (2, 3) affine map patch -> frame.
    """
    h, w = patch.shape[:2]
    a = math.radians(angle_deg)
    r = scale * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    pc = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    t = np.asarray(centre, float) - r @ pc
    m = np.c_[r, t]
    H, W = frame.shape[:2]
    warped = cv2.warpAffine(patch, m, (W, H), flags=cv2.INTER_LINEAR)
    mask = cv2.warpAffine(np.full((h, w), 255, np.uint8), m, (W, H), flags=cv2.INTER_NEAREST)
    out = frame.copy()
    out[mask > 0] = warped[mask > 0]
    return out, m


def scene(items, *, seed: int = 0, noise: float = 2.0) -> np.ndarray:
    """A table with ``items`` = [(patch, centre, angle_deg[, scale]), ...], plus noise."""
    frame = table(seed=seed)
    for it in items:
        frame, _ = paste(frame, *it)
    if noise:
        rng = np.random.default_rng(seed + 1)
        frame = (frame + rng.normal(0, noise, frame.shape)).round().clip(0, 255).astype(np.uint8)
    return frame
