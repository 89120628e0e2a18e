"""How well the captured chessboard views cover the image, for the camera page's hints.

Qt-free: corner arrays in, text and outlines out.
"""

from __future__ import annotations

import numpy as np

from services.vision.calibration import BoardSpec

__all__ = ["board_outline", "coverage_hint", "repeated_view"]

_CORNER_CELLS = {"top left": (0, 0), "top right": (0, -1), "bottom left": (-1, 0),
                 "bottom right": (-1, -1)}


def board_outline(corners: np.ndarray, board: BoardSpec) -> np.ndarray:
    """(4, 2) outer corners of a board's (cols * rows, 2) inner-corner grid, in order."""
    g = np.asarray(corners, dtype=float).reshape(board.rows, board.cols, 2)
    return np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]])


def repeated_view(corners: np.ndarray, kept: list[np.ndarray], *,
                  tol_px: float) -> tuple[int, float] | None:
    """The first kept view whose corners lie within ``tol_px`` (mean distance) of
    ``corners``, as ``(index, mean shift px)``; None when the view is new."""
    for k, c in enumerate(kept):
        shift = float(np.mean(np.linalg.norm(np.asarray(c) - corners, axis=1)))
        if shift < tol_px:
            return k, shift
    return None


def coverage_hint(corner_sets: list[np.ndarray], image_size: tuple[int, int] | None, *,
                  cells: int = 6) -> str:
    """How much of the image the captured corners cover (a ``cells`` x ``cells`` grid),
    and which of the image's corners none reached yet (where distortion is strongest)."""
    if not corner_sets or image_size is None:
        return "No views yet: show the board in the middle first, then near the edges " \
               "and corners of the image, tilted different ways."
    w, h = image_size
    hit = np.zeros((cells, cells), dtype=bool)
    for c in corner_sets:
        c = np.asarray(c, dtype=float)
        i = np.clip((c[:, 1] * cells // h).astype(int), 0, cells - 1)
        j = np.clip((c[:, 0] * cells // w).astype(int), 0, cells - 1)
        hit[i, j] = True
    missing = [name for name, ij in _CORNER_CELLS.items() if not hit[ij]]
    text = f"Corners cover {100 * hit.mean():.0f} % of the image"
    return text + (f"; none yet near the {', '.join(missing)} corner"
                   f"{'s' if len(missing) > 1 else ''}." if missing else ".") + \
        " Tilt the board (or the camera) differently between views."
