"""Which calibration the pick uses, and making one on the simulated cell when none exists.

The intrinsics and the hand-eye come from the calibration YAMLs
(``services.paths.intrinsics_path`` / ``hand_eye_path``). When they are absent and the
cell is the simulated one, the calibration engineer's headless calibration
(:func:`services.calibration.sim.sim_calibration`: chessboard views, Zhang + Park) runs once and
its result is saved there, exactly as ``gripsight calibrate --sim`` would. The pick
never reads the simulator's true mount or intrinsics; only the calibration run renders
with them, as the simulated camera's physics.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from services.pick.cell_calibration import (
    CalibrationMissing,
    CellCalibration,
    calibration_files,
    load_cell_calibration,
)
from services.settings import Settings
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    save_camera_calibration,
    save_hand_eye,
)

__all__ = ["ensure_calibration", "CalibrationRun"]

_RUN_LOCK = threading.Lock()


def _calibrate_sim_and_save(settings: Settings, *, seed: int) -> str:
    from services.calibration.sim import sim_calibration

    c = settings.calibration
    board = BoardSpec(c.board_cols, c.board_rows, c.square_mm)
    res = sim_calibration(seed=seed, board=board)
    cam_path, he_path = calibration_files(c)
    save_camera_calibration(cam_path, res.camera)
    save_hand_eye(he_path, res.hand_eye)
    return (f"no calibration files: ran the headless calibration on the simulated cell "
            f"({res.camera_views} camera views, {res.hand_eye_views} hand-eye views, RMS "
            f"{res.camera.rms_px:.3f} px) and saved {cam_path} and {he_path}")


def ensure_calibration(settings: Settings, *, simulated: bool,
                       log: Callable[[str, str], None] = lambda level, msg: None,
                       seed: int | None = None) -> CellCalibration:
    """The calibration to pick with, loaded from the YAMLs (made first on the sim cell).

    Parameters
    ----------
    settings : Settings
    simulated : bool
        Whether the cell is the simulated one (only then may a missing calibration be
        made headless).
    log : callable(level, message)
        Told which calibration is used, and whether one was made.
    seed : int, optional
        Seed of the calibration's view plan and noise (default ``settings.sim.seed``).

    Raises
    ------
    CalibrationMissing
        No files and not the simulated cell.
    CalibrationError
        A file cannot be read, or the headless calibration failed.
    """
    with _RUN_LOCK:  # two callers never calibrate at once
        try:
            cal = load_cell_calibration(settings.calibration)
        except CalibrationMissing:
            if not simulated:
                raise
            log("warning", "pick: calibrating the simulated camera (no calibration files)")
            try:
                msg = _calibrate_sim_and_save(settings, seed=settings.sim.seed if seed is None
                                              else seed)
            except (CalibrationError, ValueError) as exc:
                raise CalibrationError(f"the headless calibration failed: {exc}") from None
            log("info", f"pick: {msg}")
            cal = load_cell_calibration(settings.calibration)
    log("info", f"pick: calibration used: {cal.description}")
    return cal


class CalibrationRun:
    """:func:`ensure_calibration` in a background thread (it may take seconds).

    ``result`` and ``error`` are set when :attr:`done` is set; call :meth:`join` before
    the program ends.
    """

    def __init__(self, settings: Settings, *, simulated: bool,
                 log: Callable[[str, str], None]) -> None:
        self.result: CellCalibration | None = None
        self.error: str = ""
        self.done = threading.Event()
        self._messages: list[tuple[str, str]] = []
        self._thread = threading.Thread(target=self._run, args=(settings, simulated),
                                        name="pick-calibration", daemon=True)
        self._log = log
        self._thread.start()

    def _run(self, settings: Settings, simulated: bool) -> None:
        try:
            self.result = ensure_calibration(settings, simulated=simulated,
                                             log=lambda lv, m: self._messages.append((lv, m)))
        except Exception as exc:  # the thread boundary: report, never lose it
            self.error = f"{type(exc).__name__}: {exc}" if not isinstance(
                exc, CalibrationError) else str(exc)
        finally:
            self.done.set()

    def messages(self) -> list[tuple[str, str]]:
        """Log lines produced so far (taken once)."""
        out, self._messages = self._messages, []
        return out

    def join(self, timeout_s: float = 30.0) -> bool:
        self._thread.join(timeout_s)
        return not self._thread.is_alive()
