"""The one typed settings model: every field has a default, a unit and a description.

Loaded once by ``app`` and passed in explicitly; the settings dialog is generated from
:func:`describe`. Stored as JSON in the user's config directory (never beside the code),
written atomically. A malformed file never stops the console: :func:`load_settings`
returns the defaults for what it cannot read, plus one message per problem.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "Settings",
    "SettingsError",
    "FieldInfo",
    "describe",
    "load_settings",
    "save_settings",
    "settings_path",
    "with_value",
    "get_value",
    "ROBOT_KINDS",
    "GRIPPER_KINDS",
    "SIM_ROBOT_KIND",
    "SIM_GRIPPER_KIND",
]


ROBOT_KINDS = ("line", "ur")
GRIPPER_KINDS = ("sentence", "robotiq-2f")
# The simulated cell's names for the same kinds (``gripsight sim --robot/--gripper``).
SIM_ROBOT_KIND = {"line": "line", "ur": "ur"}
SIM_GRIPPER_KIND = {"sentence": "sentence", "robotiq-2f": "robotiq"}


def _f(default: Any, unit: str, description: str, *, choices: tuple = (), minimum=None,
       maximum=None):
    return field(default=default, metadata={"unit": unit, "description": description,
                                            "choices": choices, "min": minimum, "max": maximum})


@dataclass(frozen=True)
class CameraSettings:
    source: str = _f("sim", "", "Frame source: 'sim' (the simulated cell), a webcam index "
                     "such as '0', a stream URL (http://, rtsp://), a video file or an image folder")
    max_fps: float = _f(30.0, "Hz", "Upper bound on the frames the console reads per second",
                        minimum=1.0, maximum=120.0)


@dataclass(frozen=True)
class RobotSettings:
    kind: str = _f("line", "", "Controller kind: 'line' (Gripsight's line protocol, "
                   "docs/protocols.md section 1) or 'ur' (a Universal Robots controller: "
                   "RTDE, URScript and the Dashboard server)", choices=ROBOT_KINDS)
    host: str = _f("127.0.0.1", "", "Robot controller address (empty: use the simulated cell)")
    port: int = _f(0, "", "Robot controller TCP port (0: the simulated cell's port)",
                   minimum=0, maximum=65535)
    command_timeout_s: float = _f(5.0, "s", "Time for the controller to answer a request",
                                  minimum=0.1, maximum=60.0)
    motion_timeout_s: float = _f(30.0, "s", "Time for one motion to report done",
                                 minimum=1.0, maximum=600.0)
    reconnect_max_s: float = _f(5.0, "s", "Longest wait between reconnection attempts",
                                minimum=0.2, maximum=60.0)
    max_speed_mm_s: float = _f(250.0, "mm/s", "Speed cap: no motion is sent faster than this",
                               minimum=1.0, maximum=2000.0)
    speed_mm_s: float = _f(150.0, "mm/s", "Speed of jog and pick motions", minimum=1.0,
                           maximum=2000.0)
    jog_step_mm: float = _f(10.0, "mm", "Distance of one jog step", minimum=0.1, maximum=200.0)
    workspace_min_mm: tuple = _f((150.0, -400.0, 40.0), "mm",
                                 "Workspace lower corner (x, y, z) of the flange, base frame")
    workspace_max_mm: tuple = _f((750.0, 400.0, 700.0), "mm",
                                 "Workspace upper corner (x, y, z) of the flange, base frame")
    home_pose: tuple = _f((450.0, 0.0, 400.0, 180.0, 0.0, 0.0), "mm, deg",
                          "Home pose (x, y, z, rx, ry, rz) of the flange")
    ur_secondary_port: int = _f(30002, "", "UR controller: secondary client interface port "
                                "(URScript); robot.port is the RTDE port (30004)",
                                minimum=1, maximum=65535)
    ur_dashboard_port: int = _f(29999, "", "UR controller: Dashboard server port",
                                minimum=1, maximum=65535)
    ur_rtde_hz: float = _f(125.0, "Hz", "UR controller: RTDE state rate (CB3 up to 125 Hz, "
                           "e-Series up to 500 Hz)", minimum=1.0, maximum=500.0)
    ur_acceleration_mm_s2: float = _f(1200.0, "mm/s²", "UR controller: tool acceleration of "
                                      "every movel", minimum=10.0, maximum=5000.0)
    ur_position_tolerance_mm: float = _f(1.0, "mm", "UR controller: a motion is done when "
                                         "the TCP rests this close to the target",
                                         minimum=0.01, maximum=20.0)


@dataclass(frozen=True)
class GripperSettings:
    kind: str = _f("sentence", "", "Gripper kind: 'sentence' (Gripsight's sentence protocol, "
                   "docs/protocols.md section 2) or 'robotiq-2f' (a Robotiq 2F-85 / 2F-140 "
                   "over Modbus RTU)", choices=GRIPPER_KINDS)
    port: str = _f("", "", "Serial device of the gripper (empty: the simulated cell's pty)")
    baud: int = _f(115200, "baud", "Serial speed (8N1)", choices=(9600, 19200, 38400, 57600, 115200))
    command_timeout_s: float = _f(2.0, "s", "Time for the gripper to acknowledge a command",
                                  minimum=0.1, maximum=30.0)
    motion_timeout_s: float = _f(5.0, "s", "Time for the fingers to finish opening or closing",
                                 minimum=0.5, maximum=60.0)
    default_force_n: float = _f(8.0, "N", "Grip force when a model sets none (brought into "
                                "the gripper's range: the sentence gripper's (0, 40] N, a "
                                "Robotiq model's, e.g. 20-235 N for the 2F-85)", minimum=0.5,
                                maximum=235.0)
    min_held_force_n: float = _f(1.0, "N", "Force below which a closed gripper holds nothing",
                                 minimum=0.1, maximum=40.0)
    tcp_mm: float = _f(140.0, "mm", "Finger-tip centre (the TCP) along the flange +z axis; "
                       "the fingers close along the flange x axis", minimum=0.0, maximum=500.0)
    model: str = _f("2F-85", "", "Robotiq model (kind 'robotiq-2f'): '2F-85' (85 mm stroke, "
                    "20-235 N) or '2F-140' (140 mm stroke, 10-125 N)",
                    choices=("2F-85", "2F-140"))
    slave_id: int = _f(9, "", "Modbus slave id of a Robotiq gripper (its factory default is 9)",
                       minimum=1, maximum=247)
    finger_speed_mm_s: float = _f(50.0, "mm/s", "Finger speed of a Robotiq gripper's motions "
                                  "(2F-85: 20-150 mm/s, 2F-140: 30-250 mm/s)", minimum=20.0,
                                  maximum=250.0)


@dataclass(frozen=True)
class VisionSettings:
    detector: str = _f("SURF", "", "Keypoint detector", choices=("SURF", "SIFT", "ORB", "AKAZE"))
    hessian_threshold: float = _f(400.0, "", "SURF Hessian threshold (OpenCV's meaning)",
                                  minimum=0.0, maximum=10000.0)
    ratio: float = _f(0.75, "", "Lowe's ratio test for k-NN (k = 2) matches", minimum=0.3,
                      maximum=0.99)
    min_inliers: int = _f(12, "", "Default minimum RANSAC inliers for a new model", minimum=4,
                          maximum=1000)
    min_colour_score: float = _f(120.0, "0-255",
                                 "Default minimum colour score for a new model: the mean back "
                                 "projection inside the outline relative to the model's own "
                                 "over its teaching box, which scores 200 (in the simulated "
                                 "cell the yellow clip scores about 190-235 elsewhere, however "
                                 "loose its box; the paper's white clip 0-40 on the yellow "
                                 "clip's model)",
                                 minimum=0.0, maximum=255.0)
    library_dir: str = _f("", "", "Model library folder (empty: the user data directory)")
    max_rate_hz: float = _f(10.0, "Hz", "At most this many identifications a second in the "
                            "console; vision and the camera pane share the CPU",
                            minimum=0.5, maximum=60.0)


@dataclass(frozen=True)
class PickSettings:
    baseline_mm: float = _f(40.0, "mm", "Camera move D along its x axis between the two views",
                            minimum=5.0, maximum=300.0)
    approach_mm: float = _f(80.0, "mm", "Height above the object top of the approach pose",
                            minimum=10.0, maximum=300.0)
    lift_mm: float = _f(100.0, "mm", "Height the object is lifted before moving to the place",
                            minimum=10.0, maximum=300.0)
    grasp_depth_mm: float = _f(8.0, "mm", "How far below the object top the finger tips close",
                               minimum=0.0, maximum=50.0)
    place_position_mm: tuple = _f((450.0, 250.0, 0.0), "mm",
                                  "Where a picked object is put down (x, y, table z), base frame")
    place_pattern: str = _f("single", "", "Where picked objects go: 'single' (always the "
                            "place position), 'row' (place_cols slots from the place position, "
                            "place_pitch_mm apart) or 'grid' (place_rows x place_cols slots); "
                            "the next free slot is kept in the run log across runs",
                            choices=("single", "row", "grid"))
    place_rows: int = _f(2, "", "Rows of the 'grid' place pattern", minimum=1, maximum=50)
    place_cols: int = _f(2, "", "Slots of a row of the 'row' and 'grid' place patterns",
                         minimum=1, maximum=50)
    place_pitch_mm: tuple = _f((0.0, 80.0), "mm", "From one slot to the next along a row "
                               "(dx, dy), base frame")
    place_row_pitch_mm: tuple = _f((80.0, 0.0), "mm", "From one row of the grid to the next "
                                   "(dx, dy), base frame")
    on_stop: str = _f("hold", "", "What the gripper does on Stop", choices=("hold", "open"))
    step_timeout_s: float = _f(30.0, "s", "Longest time one pick step may take", minimum=1.0,
                               maximum=600.0)
    view2_plan: str = _f("planned", "", "Second view: 'planned' from view 1 (baseline "
                         "direction and a first re-centring move chosen so that the object "
                         "stays in the image) or 'fixed' (the paper's move, +D along camera x)",
                         choices=("planned", "fixed"))
    view_margin_px: float = _f(20.0, "px", "The object's outline stays this far inside the "
                               "image in both views", minimum=0.0, maximum=200.0)
    max_depth_sigma_mm: float = _f(4.0, "mm", "No baseline is chosen whose expected depth "
                                   "error (1 sigma, from +-0.5 px on both centres) is larger",
                                   minimum=0.1, maximum=100.0)
    max_object_height_mm: float = _f(50.0, "mm", "Tallest object the view planner allows for "
                                     "(the object's top lies between the table and this)",
                                     minimum=1.0, maximum=300.0)


@dataclass(frozen=True)
class CalibrationSettings:
    intrinsics_file: str = _f("", "", "OpenCV YAML with camera_matrix and distortion "
                              "(empty: the user data directory's camera.yaml)")
    hand_eye_file: str = _f("", "", "OpenCV YAML with the camera-to-flange transform "
                            "(empty: the user data directory's hand_eye.yaml)")
    board_cols: int = _f(9, "corners", "Chessboard inner corners along a row", minimum=3, maximum=30)
    board_rows: int = _f(6, "corners", "Chessboard inner corners along a column", minimum=3,
                         maximum=30)
    square_mm: float = _f(25.0, "mm", "Chessboard square size", minimum=1.0, maximum=200.0)


@dataclass(frozen=True)
class SimSettings:
    seed: int = _f(1, "", "Seed of the simulated scene", minimum=0, maximum=2**31 - 1)
    fps: float = _f(25.0, "Hz", "Frame rate of the simulated camera", minimum=1.0, maximum=60.0)


OPCUA_SECURITY = ("none", "Basic256Sha256", "Aes256Sha256RsaPss", "Aes128Sha256RsaOaep")


@dataclass(frozen=True)
class OpcUaSettings:
    endpoint: str = _f("opc.tcp://127.0.0.1:4840", "", "Where the cell's OPC UA server listens "
                       "(gripsight serve, and the console when console_server is on); a "
                       "non-loopback host needs security and a user (docs/opcua.md)")
    security: str = _f("none", "", "Security policy, always SignAndEncrypt ('none': no "
                       "encryption, loopback endpoints only)", choices=OPCUA_SECURITY)
    allow_anonymous: bool = _f(True, "", "Accept anonymous sessions (read-only when security "
                               "is on)")
    console_server: bool = _f(False, "", "Serve OPC UA from the console (remote control is "
                              "switched on by the operator)")


@dataclass(frozen=True)
class Settings:
    camera: CameraSettings = field(default_factory=CameraSettings)
    robot: RobotSettings = field(default_factory=RobotSettings)
    gripper: GripperSettings = field(default_factory=GripperSettings)
    vision: VisionSettings = field(default_factory=VisionSettings)
    pick: PickSettings = field(default_factory=PickSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    sim: SimSettings = field(default_factory=SimSettings)
    opcua: OpcUaSettings = field(default_factory=OpcUaSettings)


class SettingsError(ValueError):
    """A value that does not fit its field. The message names the field and the value."""


@dataclass(frozen=True)
class FieldInfo:
    key: str            # "section.name"
    section: str
    name: str
    type: type
    default: Any
    unit: str
    description: str
    choices: tuple
    minimum: float | None
    maximum: float | None


def describe() -> list[FieldInfo]:
    """Every field of :class:`Settings`, in declaration order, for generated UIs."""
    out = []
    for sec in dataclasses.fields(Settings):
        for f in dataclasses.fields(sec.default_factory):
            m = f.metadata
            out.append(FieldInfo(f"{sec.name}.{f.name}", sec.name, f.name, type(f.default),
                                 f.default, m["unit"], m["description"], m["choices"],
                                 m["min"], m["max"]))
    return out


_INFO = {i.key: i for i in describe()}


def _coerce(info: FieldInfo, value: Any) -> Any:
    t = info.type
    try:
        if t is bool:
            if not isinstance(value, bool):
                raise TypeError
            v = value
        elif t is int:
            if isinstance(value, bool) or not float(value).is_integer():
                raise TypeError
            v = int(value)
        elif t is float:
            if isinstance(value, bool):
                raise TypeError
            v = float(value)
            if not math.isfinite(v):
                raise SettingsError(f"{info.key} must be finite, got {value!r}")
        elif t is str:
            if not isinstance(value, str):
                raise TypeError
            v = value
        elif t is tuple:
            if not isinstance(value, (list, tuple)) or len(value) != len(info.default):
                raise TypeError
            v = tuple(float(x) for x in value)
            if not all(math.isfinite(x) for x in v):
                raise SettingsError(f"{info.key} must hold finite numbers, got {value!r}")
        else:  # pragma: no cover - every field is one of the above
            v = value
    except (TypeError, ValueError) as exc:
        if isinstance(exc, SettingsError):
            raise
        raise SettingsError(f"{info.key} expects {t.__name__}"
                            f"{f' of {len(info.default)} numbers' if t is tuple else ''}, "
                            f"got {value!r}") from None
    if info.choices and v not in info.choices:
        raise SettingsError(f"{info.key} must be one of {info.choices}, got {v!r}")
    if t in (int, float):
        if info.minimum is not None and v < info.minimum:
            raise SettingsError(f"{info.key} must be >= {info.minimum} {info.unit}, got {v!r}")
        if info.maximum is not None and v > info.maximum:
            raise SettingsError(f"{info.key} must be <= {info.maximum} {info.unit}, got {v!r}")
    return v


def get_value(settings: Settings, key: str) -> Any:
    sec, name = key.split(".", 1)
    return getattr(getattr(settings, sec), name)


def with_value(settings: Settings, key: str, value: Any) -> Settings:
    """A copy of ``settings`` with ``key`` ("section.name") set, validated."""
    if key not in _INFO:
        raise SettingsError(f"no setting named {key!r}")
    v = _coerce(_INFO[key], value)
    sec, name = key.split(".", 1)
    section = dataclasses.replace(getattr(settings, sec), **{name: v})
    return dataclasses.replace(settings, **{sec: section})


def to_dict(settings: Settings) -> dict:
    return {sec.name: {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in dataclasses.asdict(getattr(settings, sec.name)).items()}
            for sec in dataclasses.fields(Settings)}


def from_dict(data: Any) -> tuple[Settings, list[str]]:
    """Settings from parsed JSON; a bad value keeps its default and adds a message."""
    problems: list[str] = []
    s = Settings()
    if not isinstance(data, dict):
        return s, [f"settings must be a JSON object, got {type(data).__name__}"]
    for sec, values in data.items():
        if not isinstance(values, dict):
            problems.append(f"section {sec!r} must be an object, got {values!r:.60}")
            continue
        for name, value in values.items():
            key = f"{sec}.{name}"
            if key not in _INFO:
                problems.append(f"unknown setting {key!r} ignored")
                continue
            try:
                s = with_value(s, key, value)
            except SettingsError as exc:
                problems.append(f"{exc}; using the default {_INFO[key].default!r}")
    return s, problems


def settings_path() -> Path:
    """The user's settings file (``$GRIPSIGHT_CONFIG_DIR`` overrides the directory)."""
    env = os.environ.get("GRIPSIGHT_CONFIG_DIR")
    if env:
        return Path(env) / "settings.json"
    from platformdirs import user_config_dir

    return Path(user_config_dir("gripsight", appauthor=False)) / "settings.json"


def load_settings(path: Path | None = None) -> tuple[Settings, list[str]]:
    """Read settings; a missing file gives the defaults, a malformed one messages."""
    path = Path(path) if path is not None else settings_path()
    if not path.exists():
        return Settings(), []
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return Settings(), [f"settings file {path} could not be read ({exc}); using defaults"]
    s, problems = from_dict(data)
    return s, [f"{path}: {p}" for p in problems]


def save_settings(settings: Settings, path: Path | None = None) -> Path:
    """Write settings atomically (temporary file in the same folder, then rename)."""
    path = Path(path) if path is not None else settings_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".settings-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(to_dict(settings), fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
