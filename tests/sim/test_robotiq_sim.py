"""The simulated Robotiq 2F-85 over its real pseudo-terminal, driven by independent clients:
``pyrobotiqgripper`` (a driver written for real Robotiq grippers) and pymodbus's own
serial client. Where they and the simulator disagree, the simulator is wrong."""

from __future__ import annotations

import time

import pytest
import serial
from pymodbus.client import ModbusSerialClient
from pymodbus.framer import FramerRTU

pyrobotiqgripper = pytest.importorskip("pyrobotiqgripper")


@pytest.fixture
def sim(robotiq_sim):
    robotiq_sim.control("gripper_fault", fault=0)
    robotiq_sim.control("home")
    robotiq_sim.control("scene", seed=7)
    return robotiq_sim


@pytest.fixture
def gripper(sim):
    g = pyrobotiqgripper.RobotiqGripper(com_port=sim.gripper_port, device_id=9)
    yield g
    g.disconnect()


def _over(sim, name: str):
    o = next(o for o in sim.truth()["objects"] if o["name"] == name)
    # the finger tips 6 mm into the object, the closing axis (flange x) across its short side
    sim.control("teleport", pose=[o["x"], o["y"], 6.0 + 140.0, 180.0, 0.0, -o["yaw_deg"]])
    return o


def test_pyrobotiqgripper_activates_grips_the_clip_sees_it_and_reads_the_position(sim, gripper):
    gripper.activate()
    assert gripper.isActivated()
    clip = _over(sim, "yellow_clip")
    gripper.close(speed=128, force=40)
    assert gripper.objectDetection() == 2  # stopped by contact while closing
    truth = sim.truth()
    assert truth["gripper"]["held_object"] == "yellow_clip"
    # its position in its own units (counts, 0 = open): the clip's width on the stroke
    assert gripper.position() == round((85.0 - clip["width_mm"]) / 85.0 * 255)
    gripper.open()
    assert gripper.objectDetection() == 3  # at the requested position
    assert gripper.position() == 0
    assert not sim.truth()["gripper"]["held"]


def test_pyrobotiqgripper_closing_on_nothing_reads_no_object(sim, gripper):
    gripper.activate()
    sim.control("teleport", pose=[450.0, 0.0, 300.0, 180.0, 0.0, 0.0])
    gripper.close()
    assert gripper.objectDetection() == 3 and gripper.position() == 255


def test_pyrobotiqgripper_sees_the_overcurrent_fault_of_a_close(sim, gripper):
    gripper.activate()
    _over(sim, "yellow_clip")
    sim.control("gripper_fault", fault=0x0E, during="close")
    with pytest.raises(pyrobotiqgripper.exceptions.GripperFaultError) as err:
        gripper.close(speed=128, force=40)
    assert err.value.code == 0x0E
    assert not sim.truth()["gripper"]["held"]
    assert sim.truth()["gripper"]["fault"] == 0x0E
    gripper.activate()  # a reset and a rising rACT clear a major fault, as on a real one
    assert gripper.isActivated() and sim.truth()["gripper"]["fault"] == 0


@pytest.fixture
def client(sim):
    c = ModbusSerialClient(port=sim.gripper_port, baudrate=115200, timeout=1, retries=0)
    assert c.connect()
    yield c
    c.close()


def test_modbus_exceptions_where_a_real_2f_answers_them(client):
    assert not client.read_input_registers(2000, count=3, device_id=9).isError()
    assert client.read_input_registers(3000, count=3, device_id=9).exception_code == 2
    assert client.read_input_registers(2006, count=3, device_id=9).exception_code == 2
    assert client.write_registers(1000, [0] * 9, device_id=9).exception_code == 2
    assert client.read_coils(0, count=1, device_id=9).exception_code == 1


def _raw(sim):
    return serial.Serial(sim.gripper_port, 115200, timeout=0.3)


def _frame(body: bytes) -> bytes:
    return body + FramerRTU.compute_CRC(body).to_bytes(2, "big")


def test_a_count_of_zero_is_illegal_value_and_other_slaves_get_no_reply(sim):
    with _raw(sim) as port:
        port.write(_frame(bytes.fromhex("090407d00000")))  # read 0 registers
        assert port.read(5) == _frame(bytes.fromhex("098403"))
        port.write(_frame(bytes.fromhex("050407d00003")))  # slave 5: not this gripper
        assert port.read(11) == b""


def test_corrupted_replies_fail_their_crc_then_replies_are_sound_again(sim):
    sim.control("gripper_corrupt", replies=1)
    with _raw(sim) as port:
        for expect_ok in (False, True):
            port.write(_frame(bytes.fromhex("090407d00003")))
            reply = port.read(11)
            assert len(reply) == 11
            crc = int.from_bytes(reply[-2:], "big")
            assert FramerRTU.check_CRC(reply[:-2], crc) is expect_ok


def test_a_hung_up_port_comes_back_under_its_name(sim):
    before = sim.truth()
    assert sim.control("gripper_hang_up", seconds=0.3)["port"] == sim.gripper_port
    time.sleep(0.6)
    with _raw(sim) as port:
        port.write(_frame(bytes.fromhex("090407d00003")))
        assert len(port.read(11)) == 11
    assert before["gripper"]["model"] == "2F-85"
