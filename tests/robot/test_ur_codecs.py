"""UR codecs: RTDE round trips and garbage, UR poses (incl. near 180 deg), URScript, Dashboard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.geometry import Pose, pose_to_matrix
from services.robot.ur import dashboard as db
from services.robot.ur import rtde
from services.robot.ur import script as us
from services.robot.ur.state import URState, motion_problem, pose_error, state_from_values

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
u32 = st.integers(0, 2**32 - 1)
name = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=30)

CLIENT = st.one_of(
    st.builds(rtde.RequestProtocolVersion, st.integers(0, 65535)),
    st.just(rtde.GetControllerVersion()), st.just(rtde.Start()), st.just(rtde.Pause()),
    st.builds(rtde.SetupOutputs, st.floats(0.001, 1e6), st.lists(name, min_size=1, max_size=40)
              .map(tuple)))
CONTROLLER = st.one_of(
    st.builds(rtde.ProtocolVersionReply, st.booleans()),
    st.builds(rtde.ControllerVersion, u32, u32, u32, u32),
    st.builds(rtde.OutputSetup, st.integers(0, 255),
              st.lists(st.sampled_from([*rtde.TYPES, "NOT_FOUND"]), max_size=40).map(tuple)),
    st.builds(rtde.StartReply, st.booleans()), st.builds(rtde.PauseReply, st.booleans()),
    st.builds(rtde.DataPackage, st.integers(0, 255), st.binary(max_size=300)),
    st.builds(rtde.TextMessage, st.text(max_size=60), st.text(max_size=20), st.integers(0, 3)))


@given(CLIENT)
def test_client_messages_round_trip(msg):
    assert rtde.decode_client(rtde.encode(msg)) == msg


@given(CONTROLLER)
def test_controller_messages_round_trip(msg):
    assert rtde.decode_controller(rtde.encode(msg)) == msg


def test_the_trailing_comma_of_ur_rtde_names_no_variable():
    packet = rtde.encode(rtde.SetupOutputs(125.0, ("actual_TCP_pose",))) + b","  # as ur_rtde
    packet = bytes([0, len(packet)]) + packet[2:]
    assert rtde.decode_client(packet).names == ("actual_TCP_pose",)


def _recipes():
    return st.lists(st.sampled_from(sorted(rtde.TYPES)), min_size=1, max_size=12).map(
        lambda types: rtde.Recipe(1, tuple(f"v{i}" for i in range(len(types))), tuple(types)))


def _value(t: str):
    n = int(rtde.TYPES[t][0]) if rtde.TYPES[t][0].isdigit() else 1
    one = {"BOOL": st.booleans(), "UINT8": st.integers(0, 255), "UINT32": u32,
           "UINT64": st.integers(0, 2**64 - 1), "INT32": st.integers(-2**31, 2**31 - 1),
           "DOUBLE": finite, "VECTOR3D": finite, "VECTOR6D": finite,
           "VECTOR6INT32": st.integers(-2**31, 2**31 - 1), "VECTOR6UINT32": u32}[t]
    return one if n == 1 else st.tuples(*[one] * n)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_data_packages_round_trip(data):
    recipe = data.draw(_recipes())
    values = {n: data.draw(_value(t)) for n, t in zip(recipe.names, recipe.types, strict=True)}
    packet = rtde.encode_data(recipe, values)
    assert len(packet) == recipe.packet_size
    assert rtde.decode_data(recipe, rtde.decode_controller(packet)) == values


@given(st.binary(max_size=80))
def test_garbage_gives_typed_errors_only(data):
    for decode in (rtde.decode_client, rtde.decode_controller):
        try:
            decode(data)
        except rtde.RTDEError as exc:
            assert str(exc)
    recipe = rtde.Recipe(3, ("a", "b"), ("DOUBLE", "INT32"))
    try:
        rtde.decode_data(recipe, rtde.DataPackage(3, data))
    except rtde.RTDEError as exc:
        assert "bytes" in str(exc)


# Garbage holding a packet type byte can form a plausible header whose length swallows the
# packets after it (hypothesis found b"\x01\x00M": a 256-byte text message): no framer
# of a length-prefixed protocol can tell that from a real one. The property is for
# garbage that cannot start a packet.
_NOT_A_TYPE = st.integers(0, 255).filter(lambda v: v not in b"VvMUIOSP")


@settings(max_examples=60, deadline=None)
@given(st.lists(_NOT_A_TYPE, min_size=1, max_size=60).map(bytes),
       st.lists(st.integers(1, 40), max_size=8))
def test_the_framer_resynchronises_after_garbage(garbage, cuts):
    recipe = rtde.Recipe(1, ("timestamp", "robot_mode"), ("DOUBLE", "INT32"))
    good = [rtde.encode_data(recipe, {"timestamp": float(i), "robot_mode": 7}) for i in range(4)]
    stream = good[0] + garbage + b"".join(good[1:])
    framer = rtde.RTDEFramer()
    framer.data_size = recipe.packet_size
    out, pos = [], 0
    for c in [*cuts, len(stream)]:
        out += framer.feed(stream[pos:pos + c])
        pos += c
    out += framer.feed(stream[pos:])
    packets = [x for x in out if isinstance(x, bytes)]
    # the first packet and the last two always survive; a garbage run is reported
    assert packets[0] == good[0] and packets[-2:] == good[-2:]
    assert all(isinstance(x, (bytes, rtde.BadPacket)) for x in out)


def test_a_recipe_refuses_unknown_types_by_name():
    with pytest.raises(rtde.BadPayload, match="NOT_FOUND"):
        rtde.Recipe(1, ("actual_q",), ("NOT_FOUND",))


# --- poses -----------------------------------------------------------------------------

angle = st.floats(-180, 180)
poses = st.builds(Pose, st.floats(-900, 900), st.floats(-900, 900), st.floats(0, 900),
                  angle, angle, angle)


def _same_rotation(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    return np.allclose(a, b, atol=tol)


@given(poses)
def test_pose_to_ur_and_back_is_the_same_transform(pose):
    ur = us.pose_to_ur(pose)
    assert all(math.isfinite(v) for v in ur)
    assert np.linalg.norm(ur[3:]) <= math.pi + 1e-9
    back = us.ur_to_pose(ur)
    assert np.allclose(pose_to_matrix(back), pose_to_matrix(pose), atol=1e-8)


near_pi = st.floats(math.pi - 1e-3, math.pi)
unit = st.floats(-1, 1)
axes = st.tuples(unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(axes, near_pi)
def test_rotations_near_180_degrees_survive_the_flip(axis, theta):
    n = np.asarray(axis) / np.linalg.norm(axis)
    r = us.rotation_matrix(n * theta)
    v = us.rotation_vector(r)
    assert abs(np.linalg.norm(v) - theta) < 1e-6
    assert _same_rotation(us.rotation_matrix(v), r, 1e-7)
    # either sign of a 180 deg vector is the same rotation; the codec reads both
    assert _same_rotation(us.rotation_matrix(-n * math.pi), us.rotation_matrix(n * math.pi))


@pytest.mark.parametrize("pose, rotvec", [
    (Pose(450, 0, 400, 180, 0, 0), (math.pi, 0, 0)),      # the home pose: tool down
    (Pose(450, 0, 400, 0, 180, 0), (0, math.pi, 0)),
    (Pose(450, 0, 400, 0, 0, 180), (0, 0, math.pi)),
    (Pose(450, 0, 400, 0, 0, 90), (0, 0, math.pi / 2)),
])
def test_known_ur_poses(pose, rotvec):
    ur = us.pose_to_ur(pose)
    assert np.allclose(ur[:3], (0.45, 0.0, 0.4))
    assert np.allclose(ur[3:], rotvec, atol=1e-9)


# --- URScript ----------------------------------------------------------------------------

@given(st.integers(1, 2**31 - 1), poses, st.floats(1, 2000))
def test_movel_program_parses_back(cid, pose, speed):
    prog = us.parse_program(us.movel_program(cid, pose, speed).decode())
    names = [s.name for s in prog.body]
    assert names == ["set_tcp", "write_output_integer_register", "movel",
                     "write_output_integer_register"]
    assert prog.body[1].args == (us.STARTED_REGISTER, cid)
    assert prog.body[3].args == (us.DONE_REGISTER, cid)
    movel = prog.body[2]
    back = us.ur_to_pose(movel.args[0])
    assert back.distance_to(pose) < 1e-3  # 6 decimals of a metre on the wire
    assert pose_error(back, pose)[1] < 1e-3
    assert movel.kw("v", 0) == pytest.approx(speed / 1000, abs=1e-4)


def test_unsafe_values_never_make_a_program():
    for bad in (math.nan, math.inf, 0.0, -1.0):
        with pytest.raises(us.ScriptError):
            us.movel_program(1, Pose(450, 0, 400, 180, 0, 0), bad)
    with pytest.raises(us.ScriptError, match="command id"):
        us.movel_program(0, Pose(450, 0, 400, 180, 0, 0), 100)


@pytest.mark.parametrize("text, match", [
    ("def p():\n  popup(\"hi\")\nend\n", "popup\\(\\) is not in the URScript subset"),
    ("def p():\n  movel(p[1,2,3], a=1)\nend\n", "not a number, a pose"),
    ("def p():\n  movel(p[0.4,0,0.4,0,0,0], q=1)\nend\n", "no argument 'q'"),
    ("movel(p[0.4,0,0.4,0,0,0])\n", "starts with 'def name\\(\\):'"),
    ("def p():\n  sleep(1)\n", "does not end with 'end'"),
    ("def p():\n  sleep(-1)\nend\n", "needs a number >= 0"),
])
def test_programs_outside_the_subset_are_named(text, match):
    with pytest.raises(us.ScriptError, match=match):
        us.parse_program(text)


@given(st.text(max_size=200))
def test_script_garbage_gives_script_errors_only(text):
    try:
        us.parse_program(text)
    except us.ScriptError:
        pass


# --- Dashboard ----------------------------------------------------------------------------

@pytest.mark.parametrize("action, line, ok, value", [
    ("power_on", b"Powering on", True, ""),
    ("brake_release", b"Brake releasing\r", True, ""),
    ("unlock_protective_stop", b"Protective stop releasing", True, ""),
    ("unlock_protective_stop", b"Cannot unlock protective stop until 5s after occurrence. "
     b"Always inspect cause of protective stop before unlocking", False, ""),
    ("close_safety_popup", b"closing safety popup", True, ""),
    ("robot_mode", b"Robotmode: POWER_OFF", True, "POWER_OFF"),
    ("robot_mode", b"Robotmode: WARP_DRIVE", False, ""),
    ("safety_status", b"Safetystatus: PROTECTIVE_STOP", True, "PROTECTIVE_STOP"),
    ("remote_control", b"false", True, "false"),
    ("remote_control", b"could not understand: 'is in remote control'", False, ""),
])
def test_dashboard_replies(action, line, ok, value):
    rep = db.parse_reply(action, line)
    assert (rep.ok, rep.value) == (ok, value)
    assert rep.text == line.decode().strip("\r")


@given(st.sampled_from(sorted(db.COMMANDS)), st.binary(max_size=100))
def test_dashboard_garbage_gives_a_refusal_or_a_typed_error(action, line):
    try:
        rep = db.parse_reply(action, line)
    except db.DashboardError:
        return
    assert isinstance(rep.ok, bool)


def test_dashboard_commands_are_lines():
    assert db.encode_command("unlock_protective_stop") == b"unlock protective stop\n"
    with pytest.raises(ValueError, match="no Dashboard action 'reboot'"):
        db.encode_command("reboot")


# --- state ----------------------------------------------------------------------------------

def _state(**kw) -> URState:
    values = {"timestamp": 1.0, "actual_TCP_pose": (0.45, 0, 0.4, math.pi, 0, 0),
              "actual_TCP_speed": (0,) * 6, "robot_mode": 7, "safety_mode": 1,
              "runtime_state": 1, "output_int_register_24": 0, "output_int_register_25": 0}
    values.update(kw)
    return state_from_values(values)


@pytest.mark.parametrize("kw, reason", [
    ({}, None),
    ({"safety_mode": 3}, "protective stop"),
    ({"safety_mode": 7}, "emergency stop (ROBOT_EMERGENCY_STOP)"),
    ({"safety_mode": 5}, "safeguard stop (SAFEGUARD_STOP)"),
    ({"robot_mode": 3}, "robot not in normal mode (robot mode POWER_OFF"),
    ({"robot_mode": 5}, "robot not in normal mode (robot mode IDLE"),
])
def test_motion_problems_are_named(kw, reason):
    problem = motion_problem(_state(**kw))
    assert (problem is None) if reason is None else problem.startswith(reason)


def test_a_state_is_in_gripsight_units():
    s = _state(actual_TCP_speed=(0.1, 0, 0, 0, 0, math.radians(10)))
    assert s.pose.distance_to(Pose(450, 0, 400)) < 1e-9
    assert s.speed_mm_s == pytest.approx(100.0) and s.turn_deg_s == pytest.approx(10.0)
    with pytest.raises(ValueError, match="finite"):
        _state(actual_TCP_pose=(math.nan, 0, 0, 0, 0, 0))
