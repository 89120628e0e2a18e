"""A running ``gripsight serve`` child process: its ready line, its simulated cell's
control port, SIGTERM. For tests, benchmarks and the example that run several cells."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from services.sim.process import SimProcess

__all__ = ["CellProcess", "CellStartError"]


class CellStartError(RuntimeError):
    """The service exited or stayed silent; the message carries its log's tail."""


class CellProcess:
    """``python -m app.cli serve ...`` with its ready line read. Use :meth:`start`.

    Attributes
    ----------
    ready : dict
        The ready line (``endpoint``, ``state``, ``security``, ``pid``, ``models``, ``sim``).
    endpoint : str
    sim : SimProcess or None
        The service's simulated cell, for its control port only (``truth()``,
        ``control()``): the service owns that process and stops it.
    log_path : Path
        The service's stderr.
    """

    def __init__(self, popen: subprocess.Popen, ready: dict, log_path: Path) -> None:
        self._popen, self.ready, self.log_path = popen, ready, log_path
        self.endpoint: str = ready["endpoint"]
        self.sim = SimProcess(popen, ready["sim"], log_path, own_log=False) \
            if "sim" in ready else None

    @classmethod
    def start(cls, *args: str, env: dict | None = None, log_path: str | os.PathLike | None = None,
              timeout_s: float = 90.0) -> CellProcess:
        """Start ``gripsight serve ARGS`` and wait for its ready line."""
        if log_path is None:
            fd, name = tempfile.mkstemp(prefix="gripsight-serve-", suffix=".log")
            os.close(fd)
            log_path = name
        path = Path(log_path)
        cmd = [sys.executable, "-m", "app.cli", "serve", *args]
        full_env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
        with open(path, "ab") as log:
            popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=log, env=full_env, close_fds=True)
        try:
            ready = json.loads(SimProcess._read_ready(popen, timeout_s))
        except Exception as exc:
            SimProcess._kill(popen)
            tail = path.read_text(errors="replace")[-3000:]
            raise CellStartError(f"gripsight serve did not start ({exc}); command {cmd}; "
                                 f"log tail:\n{tail}") from None
        return cls(popen, ready, path)

    @property
    def pid(self) -> int:
        return self._popen.pid

    @property
    def running(self) -> bool:
        return self._popen.poll() is None

    def terminate(self, timeout_s: float = 20.0) -> int | None:
        """SIGTERM and wait (SIGKILL after ``timeout_s``); returns the exit code."""
        SimProcess._kill(self._popen, timeout_s)
        return self._popen.returncode

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")
