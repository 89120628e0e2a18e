"""Frame sources: picking one from a spec, clear errors, playing files and folders."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from services.camera.frame import Frame, as_bgr
from services.camera.sources import (
    CameraError,
    FrameSource,
    ImageFolderSource,
    StreamSource,
    VideoFileSource,
    WebcamSource,
    open_source,
    source_for,
)
from tests.camera.conftest import level_of


def test_spec_picks_the_source(video_file, image_folder):
    assert isinstance(source_for("0"), WebcamSource)
    assert isinstance(source_for(" 2 "), WebcamSource)
    assert isinstance(source_for("http://127.0.0.1:8080/stream.mjpg"), StreamSource)
    assert isinstance(source_for("rtsp://cam.local/live"), StreamSource)
    assert isinstance(source_for(str(video_file)), VideoFileSource)
    assert isinstance(source_for(str(image_folder)), ImageFolderSource)
    for spec in ("0", str(video_file), str(image_folder)):
        assert isinstance(source_for(spec), FrameSource)


@pytest.mark.parametrize("spec, words", [
    ("", "empty"),
    ("sim", "simulat"),
    ("/no/such/place.avi", "/no/such/place.avi"),
    ("ftp://example.com/x", "ftp://example.com/x"),
    ("camera one", "camera one"),
])
def test_bad_spec_is_a_camera_error_naming_it(spec, words):
    with pytest.raises(CameraError, match=words):
        source_for(spec)


def test_missing_webcam_names_the_device():
    index = next(i for i in range(64) if not Path(f"/dev/video{i}").exists())
    with pytest.raises(CameraError,
                       match=f"camera {index} did not open: no device /dev/video{index}"):
        open_source(str(index))


def test_folder_without_images(tmp_path):
    (tmp_path / "readme.txt").write_text("x")
    with pytest.raises(CameraError, match=f"no images in folder {tmp_path}"):
        source_for(str(tmp_path))


def test_file_that_is_not_a_video(tmp_path):
    bad = tmp_path / "broken.avi"
    bad.write_bytes(b"this is not a video" * 100)
    with pytest.raises(CameraError, match="broken.avi did not open"):
        open_source(str(bad))


def test_stream_with_nobody_listening_does_not_open():
    with socket.socket() as s:  # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/stream.mjpg"
    with pytest.raises(CameraError, match=f"stream {url} did not open"):
        StreamSource(url, open_timeout_s=1.0).open()


def test_video_plays_in_order_loops_and_is_paced(video_file):
    src = open_source(str(video_file))
    assert src.nominal_fps == pytest.approx(50.0)
    t0 = time.monotonic()
    frames = [src.read() for _ in range(12)]
    elapsed = time.monotonic() - t0
    src.close()
    assert all(f is not None and f.shape == (48, 64, 3) and f.dtype == np.uint8 for f in frames)
    levels = [round(float(f.mean())) for f in frames]
    want = [level_of(i % 5) for i in range(12)]  # looped after 5 frames
    assert np.allclose(levels, want, atol=3), levels
    # paced at the file's 50 fps: 12 frames cannot come in less than 11 periods
    assert elapsed >= 11 / 50.0 * 0.95


def test_video_without_loop_ends(video_file):
    src = VideoFileSource(video_file, loop=False)
    src.open()
    got = [src.read() for _ in range(7)]
    assert [g is not None for g in got] == [True] * 5 + [False] * 2
    assert src.at_end
    src.close()
    src.close()  # closing twice is fine
    assert src.read() is None


def test_folder_plays_sorted_grey_as_bgr_and_loops(image_folder):
    src = ImageFolderSource(image_folder, fps=100.0)
    src.open()
    imgs = [src.read() for _ in range(6)]
    src.close()
    assert all(i.shape == (48, 64, 3) for i in imgs)
    assert [int(i[0, 0, 0]) for i in imgs] == [level_of(k % 4) for k in range(6)]
    assert src.description == "images in shots (4)"


def test_folder_skips_an_image_that_does_not_decode(image_folder):
    (image_folder / "shot_01.png").write_bytes(b"\x89PNG broken")
    src = ImageFolderSource(image_folder, fps=100.0)
    src.open()
    levels = [int(src.read()[0, 0, 0]) for _ in range(3)]
    assert levels == [level_of(0), level_of(2), level_of(3)]
    assert [p.name for p in src.skipped] == ["shot_01.png"]


def test_interrupt_cuts_a_pacing_wait_short(image_folder):
    src = ImageFolderSource(image_folder, fps=0.5)  # one image every 2 s
    src.open()
    assert src.read() is not None  # the first frame is due at once
    src.interrupt()
    assert src.read() is None      # the wait for the second one was interrupted


@pytest.mark.parametrize("fps", [0, -1, float("nan"), 500])
def test_folder_fps_must_be_sane(image_folder, fps):
    with pytest.raises(CameraError, match="fps"):
        ImageFolderSource(image_folder, fps=fps)


def test_as_bgr_and_frame_validation():
    grey = np.zeros((4, 5), np.uint8)
    out = as_bgr(grey)
    assert out.shape == (4, 5, 3) and grey.shape == (4, 5)  # input untouched
    assert as_bgr(np.zeros((4, 5, 4), np.uint8)).shape == (4, 5, 3)
    with pytest.raises(ValueError, match="uint8"):
        as_bgr(np.zeros((4, 5, 3), np.float32))
    with pytest.raises(ValueError, match=r"\(4, 5, 2\)"):
        as_bgr(np.zeros((4, 5, 2), np.uint8))
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        Frame(np.zeros((4, 5), np.uint8), 0.0, 0, "x")
    img = np.zeros((4, 5, 3), np.uint8)
    f = Frame(img, 1.0, 3, "test")
    assert f.shape == (4, 5) and img.flags.writeable  # the caller's array is not changed
