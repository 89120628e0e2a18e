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


def out(step, **kw):
    print(json.dumps(dict(kw, step=step)), flush=True)


def main(host: str, ctl_host: str, ctl_port: int) -> None:
    ctl = (ctl_host, ctl_port)
    control(ctl, "teleport", pose=[420.0, -60.0, 350.0, 170.0, 10.0, 30.0])
    r = rtde_receive.RTDEReceiveInterface(host, 125.0, VARIABLES)
    time.sleep(0.3)
    out("pose", rtde=list(r.getActualTCPPose()), truth=control(ctl, "truth")["flange"],
        robot_mode=r.getRobotMode(), safety_mode=r.getSafetyMode(),
        runtime_state=r.getRuntimeState())

    d = dashboard_client.DashboardClient(host)
    d.connect()
    out("dashboard", connected=d.isConnected(), robotmode=d.robotmode(),
        remote=d.isInRemoteControl(), version=d.polyscopeVersion())

    control(ctl, "ur_state", protective_lock_s=0.4)
    control(ctl, "ur_fault", fault="protective_stop")
    time.sleep(0.1)
    seen = {"safety_mode": r.getSafetyMode(), "protective": r.isProtectiveStopped(),
            "dashboard": d.safetystatus()}
    try:
        d.unlockProtectiveStop()
        seen["early_unlock"] = "accepted"
    except Exception as exc:  # ur_rtde raises on a refusal
        seen["early_unlock"] = f"refused: {exc}"
    time.sleep(0.5)
    d.unlockProtectiveStop()
    time.sleep(0.1)
    seen["after_unlock"] = r.getSafetyMode()
    out("protective_stop", **seen)

    control(ctl, "ur_fault", fault="emergency_stop")
    time.sleep(0.1)
    seen = {"safety_mode": r.getSafetyMode(), "robot_mode": r.getRobotMode(),
            "estopped": r.isEmergencyStopped(), "dashboard": d.safetystatus()}
    control(ctl, "ur_fault", fault="release_emergency_stop")
    d.closeSafetyPopup()
    d.powerOn()
    time.sleep(0.5)
    seen["after_power_on"] = d.robotmode()
    d.brakeRelease()
    time.sleep(0.5)
    seen["after_brake_release"] = [d.robotmode(), r.getRobotMode(), r.getSafetyMode()]
    out("emergency_stop", **seen)

    d.powerOff()
    time.sleep(0.1)
    seen = {"after_power_off": [d.robotmode(), r.getRobotMode()]}
    d.brakeRelease()  # from POWER_OFF: powers on, then releases the brakes
    time.sleep(0.9)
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
