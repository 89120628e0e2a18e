"""Start and drive the simulated cell as a child process (for the console and the tests).

>>> with SimProcess.start(seed=7) as sim:          # doctest: +SKIP
...     host, port = sim.robot_address
...     sim.truth()["flange"]
[450.0, 0.0, 400.0, 180.0, 0.0, 0.0]
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["robot_address", "start_sim", "SimProcess", "SimProcessError", "SimStartError", "SimControlError"]


class SimProcessError(RuntimeError):
    """The simulator process failed (did not start, died, or did not answer)."""


class SimStartError(SimProcessError):
    """The child did not report ready; the message holds the tail of its stderr."""


class SimControlError(SimProcessError):
    """A control command was refused (``{"ok": false}``) or could not be delivered."""

    def __init__(self, message: str, reply: dict | None = None) -> None:
        super().__init__(message)
        self.reply = reply


def _tail(path: Path, n: int = 4000) -> str:
    try:
        data = path.read_bytes()
    except OSError:
        return "(no log)"
    return data[-n:].decode("utf-8", "replace").strip() or "(empty log)"


def robot_address(entry) -> tuple[str, int]:
    """(host, port) a robot link connects to: the line port, or a UR's RTDE port."""
    if isinstance(entry, dict):
        return (str(entry["host"]), int(entry["rtde"] if "rtde" in entry else entry["port"]))
    return (str(entry[0]), int(entry[1]))


class SimProcess:
    """A running ``python -m services.sim --ready-json`` child. Use :meth:`start`."""

    def __init__(self, popen: subprocess.Popen, endpoints: dict, log_path: Path,
                 own_log: bool) -> None:
        self._popen = popen
        self.endpoints = endpoints
        self.log_path = log_path
        self._own_log = own_log
        kinds = endpoints.get("kinds", {})
        self.robot_kind: str = kinds.get("robot", "line")
        self.gripper_kind: str = kinds.get("gripper", "sentence")
        # The robot's ready entry as the sim sent it: [host, port] for the line protocol,
        # an object with the kind's ports for the others.
        self.robot_endpoint = endpoints["robot"]
        self.robot_address: tuple[str, int] = robot_address(self.robot_endpoint)
        self.camera_url: str = endpoints["camera"]
        self.frame_url: str = self.camera_url.rsplit("/", 1)[0] + "/frame.jpg"
        self.gripper_port: str = endpoints["gripper"]
        self.control_address: tuple[str, int] = (endpoints["control"][0],
                                                 int(endpoints["control"][1]))

    @property
    def pid(self) -> int:
        return self._popen.pid

    @classmethod
    def start(cls, seed: int = 1, *, fps: float = 25.0, log_path: str | os.PathLike | None = None,
              timeout_s: float = 30.0, extra_args: tuple[str, ...] | list[str] = (),
              robot: str = "line", gripper: str = "sentence") -> SimProcess:
        """Launch the cell and wait for its ready line.

        Parameters
        ----------
        seed : int
            Scene seed.
        fps : float
            Camera frame rate.
        log_path : path, optional
            Where the child's stderr (its log) goes; a temporary file when omitted.
        timeout_s : float
            How long to wait for the ready line.
        extra_args : sequence of str
            More ``gripsight sim`` options (e.g. ``("--robot-port", "5000")``).
        robot, gripper : str
            The simulated device kinds (``gripsight sim --robot/--gripper``).

        Raises
        ------
        SimStartError
            The child exited or stayed silent; the message carries its stderr tail.
        """
        own = log_path is None
        if own:
            fd, name = tempfile.mkstemp(prefix="gripsight-sim-", suffix=".log")
            os.close(fd)
            path = Path(name)
        else:
            path = Path(log_path)
            path.parent.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "services.sim", "--ready-json", "--exit-with-parent",
               "--seed", str(int(seed)),
               "--fps", repr(float(fps)), "--robot", robot, "--gripper", gripper,
               *[str(a) for a in extra_args]]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(path, "ab") as log:
            popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=log, env=env, close_fds=True)
        try:
            line = cls._read_ready(popen, timeout_s)
            endpoints = json.loads(line)
            for key in ("robot", "camera", "gripper", "control"):
                if key not in endpoints:
                    raise ValueError(f"ready line lacks {key!r}: {line!r}")
        except (SimStartError, ValueError) as exc:
            cls._kill(popen)
            raise SimStartError(f"simulated cell did not start ({exc}); command {cmd}; "
                                f"stderr tail:\n{_tail(path)}") from None
        return cls(popen, endpoints, path, own)

    @staticmethod
    def _read_ready(popen: subprocess.Popen, timeout_s: float) -> str:
        """The first stdout line that is a JSON object (anything printed before is skipped)."""
        fd = popen.stdout.fileno()
        buf = b""
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.lstrip().startswith(b"{"):
                    return line.decode("utf-8", "replace")
            left = deadline - time.monotonic()
            if left <= 0:
                raise SimStartError(f"no ready line within {timeout_s:g} s")
            ready, _, _ = select.select([fd], [], [], min(left, 0.2))
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    try:
                        popen.wait(2.0)
                    except subprocess.TimeoutExpired:
                        pass
                    raise SimStartError(f"the process exited with code {popen.returncode} "
                                        "before it was ready")
                buf += chunk

    # --- control port ------------------------------------------------------------------

    def control(self, cmd: str, *, timeout_s: float = 10.0, **kw) -> dict:
        """Send one control command and return its reply.

        Raises
        ------
        SimControlError
            The cell refused the command (the reply's ``error`` is the message), or
            the connection failed or timed out.
        """
        req = dict(kw, cmd=cmd)
        try:
            data = json.dumps(req).encode("utf-8") + b"\n"
        except (TypeError, ValueError) as exc:
            raise SimControlError(f"{cmd}: arguments are not JSON: {exc}") from None
        try:
            with socket.create_connection(self.control_address, timeout=timeout_s) as s:
                s.sendall(data)
                buf = b""
                while b"\n" not in buf:
                    chunk = s.recv(65536)
                    if not chunk:
                        raise SimControlError(f"{cmd}: the cell closed the control connection")
                    buf += chunk
        except OSError as exc:
            alive = "running" if self._popen.poll() is None else f"exited ({self._popen.returncode})"
            raise SimControlError(f"{cmd}: control port {self.control_address} failed: {exc} "
                                  f"(process {alive})") from None
        reply = json.loads(buf.split(b"\n", 1)[0])
        if not reply.get("ok"):
            raise SimControlError(str(reply.get("error", reply)), reply)  # names the cmd
        return reply

    def truth(self) -> dict:
        """Ground truth: flange pose, objects, gripper, chessboard (see docs/sim.md)."""
        return self.control("truth")

    # --- life cycle --------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._popen.poll() is None

    @staticmethod
    def _kill(popen: subprocess.Popen, timeout_s: float = 5.0) -> None:
        if popen.poll() is None:
            popen.send_signal(signal.SIGTERM)
            try:
                popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                popen.kill()
                popen.wait(5.0)
        if popen.stdout is not None:
            popen.stdout.close()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, wait up to ``timeout_s``, then SIGKILL. Returns the exit code."""
        self._kill(self._popen, timeout_s)
        if self._own_log:
            try:
                self.log_path.unlink()
            except OSError:
                pass
        return self._popen.returncode

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else f"exited {self._popen.returncode}"
        return f"<SimProcess pid={self.pid} {state} robot={self.robot_address} camera={self.camera_url}>"


def start_sim(settings, **kw) -> SimProcess:
    """The simulated cell with the device kinds ``settings`` name (robot.kind, gripper.kind).

    ``seed`` defaults to ``settings.sim.seed``; other keywords go to :meth:`SimProcess.start`.
    """
    from services.settings import SIM_GRIPPER_KIND, SIM_ROBOT_KIND

    return SimProcess.start(seed=kw.pop("seed", settings.sim.seed), fps=settings.sim.fps,
                            robot=SIM_ROBOT_KIND[settings.robot.kind],
                            gripper=SIM_GRIPPER_KIND[settings.gripper.kind], **kw)
