"""The pick and the 3-D position take identification results only, never a track."""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore

from services.camera.frame import Frame
from services.pick.sequence import PickSequence
from services.settings import Settings
from services.vision.features import Features
from services.vision.results import Identification, StageTimings
from services.vision.tracking import TrackedDetection, TrackedFrame
from services.vision_worker import VisionResult


class _Source(QtCore.QObject):
    identified = QtCore.Signal(object)
    disconnected = QtCore.Signal(str)


def _track(seq: int) -> TrackedDetection:
    c = np.array([[0.0, 0], [10, 0], [10, 5], [0, 5]])
    return TrackedDetection("yellow_clip", 1, "verified", seq, c, np.array([5.0, 2.5]), 0.0,
                            np.eye(3), 30, seq - 3, 0.0)


def _ident(dets) -> Identification:
    return Identification(tuple(dets), Features.empty(), (480, 640), "SURF", StageTimings())


def test_a_tracked_detection_is_never_handed_to_the_pick(qtbot):
    vision, robot, gripper = _Source(), _Source(), _Source()
    seq = PickSequence(robot, gripper, vision, settings=Settings(), calibration=None)
    logs, used = [], []
    seq.log.connect(lambda level, msg: logs.append((level, msg)))
    seq._running = True           # a cycle waiting for its view
    seq._vision_wait = used.append
    frame = Frame(np.zeros((480, 640, 3), np.uint8), 1.0, 7, "test")
    # what the tracker makes, as it is and dressed up as an identification result
    vision.identified.emit(TrackedFrame(7, 1.0, (_track(7),)))
    vision.identified.emit(VisionResult(frame, _ident([_track(7)])))
    assert used == []
    assert [lvl for lvl, _ in logs] == ["error", "error"]
    assert "TrackedFrame is not an identification result" in logs[0][1]
    assert "TrackedDetection" in logs[1][1]
    # an identification result is used
    verified = VisionResult(frame, _ident([]))
    vision.identified.emit(verified)
    assert used == [verified]
    seq._running = False

