"""The device-kind interface: a setting names the link; the sim offers the same kinds.

Shared by the Universal Robots and Robotiq issues: ``robot.kind`` / ``gripper.kind`` pick
the link class (services/links.py), ``gripsight sim --robot/--gripper`` the simulated
controller, and the ready line says which kinds run.
"""

from __future__ import annotations

import dataclasses

import pytest

from services.links import LinkKindError, make_gripper_link, make_robot_link
from services.settings import GripperSettings, RobotSettings, Settings, with_value
from services.sim.process import robot_address


def test_default_kinds_are_todays_links(qtbot):
    from services.gripper.link import GripperLink
    from services.robot.link import RobotLink

    s = Settings()
    assert (s.robot.kind, s.gripper.kind) == ("line", "sentence")
    robot = make_robot_link(s.robot, poll_pose_hz=None)
    gripper = make_gripper_link(s.gripper, poll_status_hz=None)
    try:
        assert type(robot) is RobotLink and type(gripper) is GripperLink
    finally:
        robot.close()
        gripper.close()


def test_an_unknown_kind_is_refused_by_name():
    with pytest.raises(LinkKindError, match="robot.kind 'kuka' is not one of 'line', 'ur'"):
        make_robot_link(dataclasses.replace(RobotSettings(), kind="kuka"))
    with pytest.raises(LinkKindError, match="gripper.kind 'schunk'"):
        make_gripper_link(dataclasses.replace(GripperSettings(), kind="schunk"))


def test_the_settings_refuse_a_kind_they_do_not_list():
    with pytest.raises(ValueError, match="kuka"):
        with_value(Settings(), "robot.kind", "kuka")


def test_robot_address_from_either_ready_entry():
    assert robot_address(["127.0.0.1", 4000]) == ("127.0.0.1", 4000)
    assert robot_address({"kind": "ur", "host": "127.0.0.7", "rtde": 30004,
                          "secondary": 30002, "dashboard": 29999}) == ("127.0.0.7", 30004)


def test_the_ready_line_names_the_kinds(tmp_path):
    from services.sim.process import SimProcess

    sim = SimProcess.start(seed=1, log_path=tmp_path / "sim.log")
    try:
        assert (sim.robot_kind, sim.gripper_kind) == ("line", "sentence")
        assert sim.endpoints["kinds"] == {"robot": "line", "gripper": "sentence"}
    finally:
        sim.stop()


def test_the_sim_refuses_a_kind_it_does_not_offer(capsys):
    import argparse

    from services.sim import cli

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    with pytest.raises(SystemExit):
        p.parse_args(["--robot", "kuka"])
    assert "invalid choice: 'kuka'" in capsys.readouterr().err
