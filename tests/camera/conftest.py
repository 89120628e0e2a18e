"""Recordings the camera tests play: made here, in the test's own folder."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


def level_of(i: int) -> int:
    """Grey level of frame ``i`` of the recordings below (frames are told apart by it)."""
    return 30 + 40 * i


@pytest.fixture
def video_file(tmp_path):
    """A 5-frame, 64x48, 50 fps Motion-JPEG AVI; frame i is uniform grey level_of(i)."""
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (64, 48))
    assert writer.isOpened(), "this OpenCV build cannot write MJPG AVI"
    for i in range(5):
        writer.write(np.full((48, 64, 3), level_of(i), np.uint8))
    writer.release()
    return path


@pytest.fixture
def image_folder(tmp_path):
    """Four PNGs named out of creation order, one of them grey, plus a non-image file."""
    folder = tmp_path / "shots"
    folder.mkdir()
    for i in (2, 0, 3, 1):
        img = np.full((48, 64, 3), level_of(i), np.uint8)
        if i == 3:
            img = img[:, :, 0]  # a grey PNG: the source must still give BGR
        cv2.imwrite(str(folder / f"shot_{i:02d}.png"), img)
    (folder / "notes.txt").write_text("not an image")
    return folder
