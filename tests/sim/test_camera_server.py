"""The MJPEG camera as the console sees it: cv2.VideoCapture over real loopback HTTP."""

from __future__ import annotations

import socket
import time
import urllib.request

import cv2
import numpy as np
import pytest


def _shift(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    ga = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gb = cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(np.float32)
    win = cv2.createHanningWindow(ga.shape[::-1], cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(ga, gb, win)
    return dx, dy


@pytest.fixture
def capture(sim):
    cap = cv2.VideoCapture(sim.camera_url, cv2.CAP_FFMPEG)
    assert cap.isOpened(), f"cv2.VideoCapture could not open {sim.camera_url}"
    yield cap
    cap.release()


def test_videocapture_reads_a_stream_of_frames(capture):
    frames, t0 = [], time.monotonic()
    while time.monotonic() - t0 < 1.5:
        ok, img = capture.read()
        assert ok
        frames.append(img)
    assert frames[0].shape == (480, 640, 3) and frames[0].dtype == np.uint8
    # frames keep coming (the rate itself is measured by the benchmark, not asserted here)
    assert len(frames) >= 10
    assert not np.array_equal(frames[-1], frames[-2])  # fresh frames: the sensor noise differs


def test_a_robot_move_shifts_the_image(sim, capture):
    for _ in range(5):
        ok, before = capture.read()
        assert ok
    # +40 mm along base x at 370 mm from the table: the scene moves ~88 px along image v
    sim.control("teleport", pose=[490.0, 0.0, 400.0, 180.0, 0.0, 0.0])
    deadline = time.monotonic() + 3.0
    dx = dy = 0.0
    while time.monotonic() < deadline:
        ok, after = capture.read()
        assert ok
        dx, dy = _shift(before, after)
        if abs(dy) > 40:
            break
    assert 70 < dy < 105 and abs(dx) < 8, (dx, dy)


def test_frame_endpoint_and_unknown_paths(sim):
    with urllib.request.urlopen(sim.frame_url, timeout=5) as r:
        assert r.headers["Content-Type"] == "image/jpeg"
        flange = [float(v) for v in r.headers["X-Flange"].split()]
        img = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
    assert np.allclose(flange, [450, 0, 400, 180, 0, 0], atol=1e-3)
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(sim.camera_url.replace("stream.mjpg", "nope"), timeout=5)
    assert err.value.code == 404


def test_clients_that_vanish_do_not_hurt_the_stream(sim):
    host, port = sim.camera_url.split("//")[1].split("/")[0].split(":")
    for _ in range(5):
        s = socket.create_connection((host, int(port)), timeout=2)
        s.sendall(b"GET /stream.mjpg HTTP/1.0\r\n\r\n")
        s.recv(2000)  # headers and the start of a part
        s.close()  # mid-part
    s = socket.create_connection((host, int(port)), timeout=2)
    s.sendall(b"garbage that is not HTTP\r\n\r\n")
    s.recv(1000)
    s.close()
    cap = cv2.VideoCapture(sim.camera_url, cv2.CAP_FFMPEG)
    try:
        ok, img = cap.read()
        assert ok and img.shape == (480, 640, 3)
    finally:
        cap.release()
    assert sim.truth()["ok"]
