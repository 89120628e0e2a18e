"""Builds the parts of a headless cell (links, capture, vision, the pick sequence).

    [settings.robot.kind] --make_robot_link--> robot link
    [settings.gripper.kind] --make_gripper_link--> gripper link
    [camera spec] --start_capture--> capture worker --latest--> start_vision --> vision worker
    robot, gripper, vision worker --> PickSequence

Used by ``gripsight pick`` (:mod:`app.headless_pick`) and ``gripsight serve``
(:mod:`app.serve`); the parts go into :class:`services.cell.headless.HeadlessCell`.
"""

from __future__ import annotations

from services.cell.headless import HeadlessCell

__all__ = ["cell_parts", "build_cell"]


def cell_parts(settings, *, camera: str, calibration, models) -> dict:
    """The keyword arguments of :class:`HeadlessCell`: links (not yet connected), the
    capture worker on ``camera``, the vision worker with ``models``, the sequence."""
    from services.camera.worker import start_capture
    from services.links import make_gripper_link, make_robot_link
    from services.pick.sequence import PickSequence
    from services.vision.features import DetectorSettings
    from services.vision_worker import start_vision

    robot = make_robot_link(settings.robot, poll_pose_hz=None)
    gripper = make_gripper_link(settings.gripper, poll_status_hz=None)
    capture = start_capture(camera, max_fps=settings.camera.max_fps)
    vision = start_vision(capture[1].latest, detector=DetectorSettings.from_settings(settings.vision),
                          models=models)
    sequence = PickSequence(robot, gripper, vision[1], settings=settings,
                            calibration=calibration)
    return {"robot": robot, "gripper": gripper, "capture": capture, "vision": vision,
            "sequence": sequence}


def build_cell(settings, *, camera: str, calibration, models, log=None) -> HeadlessCell:
    """A :class:`HeadlessCell` of these settings (call its ``connect`` next)."""
    return HeadlessCell(settings, **cell_parts(settings, camera=camera, calibration=calibration,
                                               models=models), log=log)
