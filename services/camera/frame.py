"""One captured image and when it was taken."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Frame", "as_bgr"]


@dataclass(frozen=True)
class Frame:
    """A captured image. Frames are shared between threads: treat ``image`` as read-only
    (the capture worker marks the arrays it makes read-only).

    Attributes
    ----------
    image : (H, W, 3) uint8
        BGR, as OpenCV gives it.
    timestamp : float
        ``time.monotonic()`` when the capture returned, s.
    seq : int
        Counts frames of one capture worker, from 0; never repeats.
    source : str
        Description of the source, e.g. ``"webcam 0"`` or the stream URL.
    exposed : float
        When the image was exposed, on the same monotonic clock, s: the stream's
        ``X-Timestamp``, a webcam driver's buffer timestamp, or else ``timestamp`` less
        the source's measured latency. Defaults to ``timestamp``.
    exposure : str
        Where ``exposed`` came from: ``"stream"``, ``"driver"``, ``"latency"`` (arrival
        less the measured latency) or ``"arrival"`` (nothing better known).
    """

    image: np.ndarray
    timestamp: float
    seq: int
    source: str
    exposed: float | None = None
    exposure: str = "arrival"

    def __post_init__(self) -> None:
        if self.exposed is None:
            object.__setattr__(self, "exposed", float(self.timestamp))
        img = self.image
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 \
                or img.shape[2] != 3:
            got = (f"{img.dtype} array of shape {img.shape}" if isinstance(img, np.ndarray)
                   else type(img).__name__)
            raise ValueError(f"Frame.image must be an (H, W, 3) uint8 BGR array, got {got}")

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return int(self.image.shape[0]), int(self.image.shape[1])


def as_bgr(image: np.ndarray) -> np.ndarray:
    """Return ``image`` as an (H, W, 3) uint8 BGR array (a new array when converted).

    Parameters
    ----------
    image : (H, W) or (H, W, 1) or (H, W, 3) or (H, W, 4) uint8
        Grey, BGR or BGRA as OpenCV decoders return them.

    Raises
    ------
    ValueError
        For another dtype, rank or channel count; the message names what arrived.
    """
    import cv2

    if not isinstance(image, np.ndarray):
        raise ValueError(f"expected an image array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        return cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return image
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    raise ValueError(f"expected a grey, BGR or BGRA image, got shape {image.shape}")
