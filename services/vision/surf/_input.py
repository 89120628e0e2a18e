"""Input checking for the SURF front end."""

from __future__ import annotations

import cv2
import numpy as np

# ----------------------------------------------------------------------------------
# input checking
# ----------------------------------------------------------------------------------

def _what(a: object) -> str:
    if isinstance(a, np.ndarray):
        return f"dtype {a.dtype}, shape {a.shape}"
    return f"type {type(a).__name__}"


def _as_gray(image: object) -> np.ndarray:
    """Return a C-contiguous uint8 (H, W) grey view/copy of ``image``; never modifies it.

    Accepts uint8 (H, W), (H, W, 1), BGR (H, W, 3) and BGRA (H, W, 4).
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy.ndarray of uint8, got {_what(image)}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must have dtype uint8, got {_what(image)}")
    if image.ndim == 3 and image.shape[2] in (1, 3, 4):
        pass
    elif image.ndim != 2:
        raise ValueError(
            f"image must be (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, got {_what(image)}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"image is empty: {_what(image)}")
    if image.ndim == 3:
        if image.shape[2] == 3:
            return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if image.shape[2] == 4:
            return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
        image = image[:, :, 0]
    return np.ascontiguousarray(image)


def _check_mask(mask: object, shape: tuple[int, int]) -> np.ndarray | None:
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray):
        raise ValueError(f"mask must be a numpy.ndarray of uint8 or None, got {_what(mask)}")
    if mask.dtype != np.uint8 or mask.ndim != 2 or mask.shape != tuple(shape):
        raise ValueError(
            f"mask must be uint8 of the image's shape {tuple(shape)}, got {_what(mask)}")
    return mask
