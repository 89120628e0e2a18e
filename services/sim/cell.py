"""The simulated cell: one world, a robot controller, a gripper, a camera and a control port.

All shared state (the world, the robot's motion, the gripper model) is guarded by one
re-entrant lock, :attr:`Cell.lock`. Renders are made from a copy of the world taken
under the lock, so the camera never holds it while drawing.
"""

from __future__ import annotations

import importlib
import logging
import threading
import time

import numpy as np

from services.geometry import Pose, matrix_to_pose, pose_to_matrix
from services.sim.camera_server import CameraServer
from services.sim.control import ControlServer
from services.sim.light import Light
from services.sim.world import DEFAULT_MOUNT, GRIPPER_TCP_MM, HOME_POSE, World, default_intrinsics

__all__ = ["Cell", "CellError", "SIM_ROBOTS", "SIM_GRIPPERS"]

# One simulated controller per device kind (``gripsight sim --robot/--gripper``), each
# speaking the wire protocol the real device speaks, all moving the same world.
# A robot kind is built as ``cls(cell, host=, port=)`` and offers start/stop, up, moving,
# muted, set_muted, teleport, bring_up/take_down and ``endpoint()`` (its --ready-json
# entry); a gripper kind is built as ``cls(cell)`` and offers start/stop, port (the
# pseudo-terminal), status(), reset(), held, lose_object(), muted and dropped_bytes.
SIM_ROBOTS: dict[str, tuple[str, str]] = {
    "line": ("services.sim.robot_server", "RobotServer"),
    "ur": ("services.sim.ur", "URController"),
}
SIM_GRIPPERS: dict[str, tuple[str, str]] = {
    "sentence": ("services.sim.gripper_sim", "GripperSim"),
    "robotiq": ("services.sim.robotiq", "RobotiqSim"),
}


def _device_class(table: dict[str, tuple[str, str]], what: str, kind: str):
    try:
        module, name = table[kind]
    except KeyError:
        raise CellError(f"no simulated {what} of kind {kind!r} (kinds: "
                        f"{', '.join(table)})") from None
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise CellError(f"the simulated {what} of kind {kind!r} ({module}.{name}) cannot be "
                        f"loaded: {exc}") from exc

log = logging.getLogger("gripsight.sim")


class CellError(ValueError):
    """A control request the cell cannot honour; the message says what arrived."""


class Cell:
    """Owns the world and the four servers.

    Parameters
    ----------
    seed : int
        Scene seed (:meth:`World.random`); also seeds the sensor noise.
    fps : float
        Camera frame rate.
    host : str
        Interface every server binds to (loopback by default).
    robot_port, camera_port, control_port : int
        0 picks an ephemeral port.
    n_distractors : int
        Objects besides the two clips.
    robot_kind, gripper_kind : str
        Which simulated controller stands in for each device (:data:`SIM_ROBOTS`,
        :data:`SIM_GRIPPERS`).
    light : Light, optional
        Exposure, light colour and white balance of the camera (:mod:`services.sim.light`);
        changed at run time with :meth:`set_light` (the control port's ``light``).
    plain_blocks : bool
        Put the texture-poor blocks (``world.PLAIN_BLOCKS``) in every scene.
    """

    def __init__(self, seed: int = 1, *, fps: float = 25.0, host: str = "127.0.0.1",
                 robot_port: int = 0, camera_port: int = 0, control_port: int = 0,
                 n_distractors: int = 3, robot_kind: str = "line",
                 gripper_kind: str = "sentence", light: Light | None = None,
                 plain_blocks: bool = False) -> None:
        robot_cls = _device_class(SIM_ROBOTS, "robot", robot_kind)
        gripper_cls = _device_class(SIM_GRIPPERS, "gripper", gripper_kind)
        self.robot_kind, self.gripper_kind = robot_kind, gripper_kind
        self.lock = threading.RLock()
        self.seed = int(seed)
        self.light = light or Light()
        self.plain_blocks = bool(plain_blocks)
        self.world = World.random(self.seed, n_distractors=n_distractors,
                                  plain_blocks=self.plain_blocks)
        self.world.set_flange(pose_to_matrix(HOME_POSE))
        self.robot = robot_cls(self, host=host, port=robot_port)
        self.gripper = gripper_cls(self)
        self.camera = CameraServer(self, host=host, port=camera_port, fps=fps, seed=self.seed)
        self.control = ControlServer(self, host=host, port=control_port)
        self.started_at = time.monotonic()
        self._started = False

    # --- life cycle --------------------------------------------------------------------

    def start(self) -> None:
        self.robot.start()
        self.gripper.start()
        self.camera.start()
        self.control.start()
        self._started = True

    def stop(self) -> None:
        """Stop every server and thread (idempotent)."""
        if not self._started:
            self.gripper.stop()
            self.camera.stop()
            return
        self._started = False
        for part in (self.control, self.camera, self.robot, self.gripper):
            try:
                part.stop()
            except Exception:
                log.exception("stopping %s failed", type(part).__name__)

    def __enter__(self) -> Cell:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def endpoints(self) -> dict:
        """What a client needs to reach the cell (the ``--ready-json`` line)."""
        return {"robot": self.robot.endpoint(), "camera": self.camera.url,
                "gripper": self.gripper.port, "control": [self.control.host, self.control.port],
                "kinds": {"robot": self.robot_kind, "gripper": self.gripper_kind}}

    # --- ground truth ------------------------------------------------------------------

    def truth(self) -> dict:
        intr = default_intrinsics()
        with self.lock:
            w = self.world
            flange = matrix_to_pose(w.T_base_flange).as_tuple()
            cb = w.chessboard.truth()
            cb["shown"] = w.mode == "calibration"
            cb["corners_base"] = w.chessboard.corners_base().tolist()
            return {
                "ok": True,
                "flange": list(flange),
                "moving": self.robot.moving,
                "robot_server_up": self.robot.up,
                "robot_muted": self.robot.muted,
                "gripper_muted": self.gripper.muted,
                "mount": np.asarray(DEFAULT_MOUNT).tolist(),
                "tcp_mm": GRIPPER_TCP_MM,
                "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                               "width": intr.width, "height": intr.height,
                               "dist": list(intr.dist)},
                "objects": w.truth_objects(),
                "gripper": self.gripper.status(),
                "chessboard": cb,
                "mode": w.mode,
                "seed": w.seed,
                "light": self.light.to_dict(time.monotonic() - self.started_at),
                "time": time.time(),
                "monotonic": time.monotonic(),
            }

    def stats(self) -> dict:
        return {"ok": True, "camera": self.camera.stats(),
                "uptime_s": round(time.monotonic() - self.started_at, 3),
                "gripper_dropped_bytes": self.gripper.dropped_bytes}

    # --- test set-up -------------------------------------------------------------------

    def new_scene(self, seed: int, *, n_distractors: int = 3, layout: str = "paper",
                  plain_blocks: bool | None = None) -> None:
        """Re-randomise the objects (``World.random``'s ``layout``); the gripper is reset
        open and empty; mode is kept. ``plain_blocks`` None keeps the cell's choice
        (``--plain-blocks``)."""
        world = World.random(seed, n_distractors=n_distractors, layout=layout,
                             plain_blocks=self.plain_blocks if plain_blocks is None
                             else bool(plain_blocks))
        with self.lock:
            world.set_flange(self.world.T_base_flange)
            world.set_mode(self.world.mode)
            self.world = world
            self.gripper.reset()
        log.info("new scene, seed %d", seed)

    def set_light(self, **changes) -> Light:
        """Change the light (fields of :class:`services.sim.light.Light`); returns it."""
        with self.lock:
            self.light = self.light.with_changes(**changes)
            log.info("light: %s", self.light.to_dict())
            return self.light

    def light_gains(self) -> np.ndarray:
        """(3,) B, G, R gains of the camera's frame now (auto white balance included)."""
        return self.light.gains_at(time.monotonic() - self.started_at)

    def _forget_if_held(self, name: str) -> None:
        if self.gripper.held is not None and self.gripper.held.name == name:
            self.gripper.lose_object()

    def place(self, name: str, x: float, y: float, yaw_deg: float | None = None) -> None:
        with self.lock:
            self._forget_if_held(name)
            self.world.place(name, x, y, yaw_deg)

    def remove(self, name: str) -> None:
        with self.lock:
            self._forget_if_held(name)
            self.world.remove(name)

    def set_mode(self, mode: str) -> None:
        with self.lock:
            self.world.set_mode(mode)

    def teleport(self, pose: Pose, *, why: str = "teleported (control port)") -> None:
        self.robot.teleport(pose_to_matrix(pose), why=why)

    def home(self) -> None:
        self.teleport(HOME_POSE, why="teleported home (control port)")

    def set_robot_server(self, up: bool) -> None:
        if up:
            self.robot.bring_up()
        else:
            self.robot.take_down()
