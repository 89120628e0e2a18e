"""Drive the simulated UR controller with ``ur_rtde`` (an independent client) and print
what it saw, one JSON object per line. Run as a child process by test_ur_rtde_client.py
(a client crash, e.g. a segmentation fault, must not take pytest down).

    python -m tests.sim.ur_rtde_probe HOST CONTROL_HOST CONTROL_PORT
"""

from __future__ import annotations

import json
import socket
import sys
import time

import dashboard_client
import rtde_receive

VARIABLES = ["timestamp", "actual_TCP_pose", "actual_TCP_speed", "robot_mode", "safety_mode",
             "runtime_state", "safety_status_bits", "robot_status_bits"]


def control(address, cmd, **kw):
    with socket.create_connection(address, timeout=5) as s:
        s.sendall(json.dumps(dict(kw, cmd=cmd)).encode() + b"\n")
        buf = b""
        while b"\n" not in buf:
            buf += s.recv(65536)
    return json.loads(buf)


def wait_for(read, want, timeout_s=10.0):
    """Poll ``read()`` until it gives ``want`` or the time is up; the last value read."""
    end = time.monotonic() + timeout_s
    while (v := read()) != want and time.monotonic() < end:
        time.sleep(0.02)
    return v


def out(step, **kw):
    print(json.dumps(dict(kw, step=step)), flush=True)


def main(host: str, ctl_host: str, ctl_port: int) -> None:
    ctl = (ctl_host, ctl_port)
    control(ctl, "teleport", pose=[420.0, -60.0, 350.0, 170.0, 10.0, 30.0])
    r = rtde_receive.RTDEReceiveInterface(host, 125.0, VARIABLES)
    wait_for(lambda: round(r.getActualTCPPose()[0], 3), 0.42)
    out("pose", rtde=list(r.getActualTCPPose()), truth=control(ctl, "truth")["flange"],
        robot_mode=r.getRobotMode(), safety_mode=r.getSafetyMode(),
        runtime_state=r.getRuntimeState())

    d = dashboard_client.DashboardClient(host)
    d.connect()
    out("dashboard", connected=d.isConnected(), robotmode=d.robotmode(),
        remote=d.isInRemoteControl(), version=d.polyscopeVersion())

    control(ctl, "ur_state", protective_lock_s=3.0)
    control(ctl, "ur_fault", fault="protective_stop")
    t_stop = time.monotonic()
    seen = {"safety_mode": wait_for(r.getSafetyMode, 3), "protective": r.isProtectiveStopped(),
            "dashboard": d.safetystatus()}
    try:
        d.unlockProtectiveStop()
        seen["early_unlock"] = "accepted"
    except Exception as exc:  # ur_rtde raises on a refusal
        seen["early_unlock"] = f"refused: {exc}"
    seen["early_within_lock"] = time.monotonic() - t_stop < 3.0
    time.sleep(max(0.0, 3.2 - (time.monotonic() - t_stop)))
    d.unlockProtectiveStop()
    seen["after_unlock"] = wait_for(r.getSafetyMode, 1)
    out("protective_stop", **seen)

    control(ctl, "ur_fault", fault="emergency_stop")
    seen = {"safety_mode": wait_for(r.getSafetyMode, 7), "robot_mode": wait_for(r.getRobotMode, 3),
            "estopped": r.isEmergencyStopped(), "dashboard": d.safetystatus()}
    control(ctl, "ur_fault", fault="release_emergency_stop")
    d.closeSafetyPopup()
    d.powerOn()
    seen["after_power_on"] = wait_for(d.robotmode, "Robotmode: IDLE")
    d.brakeRelease()
    wait_for(r.getRobotMode, 7)
    seen["after_brake_release"] = [d.robotmode(), r.getRobotMode(), r.getSafetyMode()]
    out("emergency_stop", **seen)

    d.powerOff()
    wait_for(r.getRobotMode, 3)
    seen = {"after_power_off": [d.robotmode(), r.getRobotMode()]}
    d.brakeRelease()  # from POWER_OFF: powers on, then releases the brakes
    wait_for(r.getRobotMode, 7)
    seen["after_brake_release"] = [d.robotmode(), r.getRobotMode()]
    control(ctl, "ur_state", remote=False)
    seen["remote_after_local"] = d.isInRemoteControl()
    control(ctl, "ur_state", remote=True)
    out("power", **seen)
    d.disconnect()
    r.disconnect()
    out("end")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
