"""A simulated serial device on a pseudo-terminal: what every simulated gripper shares.

The host opens :attr:`PtyDevice.port` as a serial port; the slave side is put in raw
mode so bytes pass unchanged. The simulator keeps the slave open itself, so the host
may close and reopen the port at will. One thread reads what the host sends
(:meth:`PtyDevice._receive`) and steps the device's model in time
(:meth:`PtyDevice._step`), every :data:`STEP_S` while it moves.

With ``stable_name`` the device is reached through a symbolic link that always points
at its current pseudo-terminal, as udev's ``/dev/serial/by-id/...`` names point at a
USB adapter's ``/dev/ttyUSBn``: :meth:`PtyDevice.hang_up` then closes the terminal
(the host's reads fail: an adapter pulled out) and, after a pause, opens a new one
under the same name (the adapter plugged back in).
"""

from __future__ import annotations

import logging
import os
import select
import shutil
import tempfile
import termios
import threading
import time
import tty

__all__ = ["PtyDevice", "STEP_S"]

log = logging.getLogger("gripsight.sim.pty")

STEP_S = 0.01


class PtyDevice:
    """Base of a simulated serial device (abstract: ``_receive``, ``_step``, ``_moving``).

    Parameters
    ----------
    name : str
        For log lines and the thread's name ("gripper").
    stable_name : str or None
        File name of a symbolic link, in a private temporary folder, that :attr:`port`
        names instead of the pseudo-terminal itself (see the module's docstring).
    """

    def __init__(self, name: str, *, stable_name: str | None = None) -> None:
        self._name = name
        self._io_lock = threading.Lock()
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.dropped_bytes = 0
        self._muted = threading.Event()
        self._hung_up_until = 0.0
        self._link_dir = tempfile.mkdtemp(prefix="gripsight-pty-") if stable_name else None
        self._open_pty()
        if stable_name:
            self.port = os.path.join(self._link_dir, stable_name)
            self._point_link()
        else:
            self.port = self.tty_name

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        os.set_blocking(self._master, False)
        self.tty_name = os.ttyname(self._slave)

    def _point_link(self) -> None:
        tmp = self.port + ".new"
        os.symlink(self.tty_name, tmp)
        os.replace(tmp, self.port)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1

    # --- to be provided ----------------------------------------------------------------
    def _receive(self, data: bytes) -> None:
        raise NotImplementedError

    def _step(self, dt: float) -> None:
        raise NotImplementedError

    def _moving(self) -> bool:
        raise NotImplementedError

    # --- power and wiring --------------------------------------------------------------
    @property
    def muted(self) -> bool:
        return self._muted.is_set()

    def set_muted(self, muted: bool) -> None:
        """Mute (as if the device lost power behind a live serial adapter: bytes from
        the host vanish, nothing is sent, the model stays where it is) or unmute."""
        if muted:
            self._muted.set()
        else:
            self._muted.clear()
        log.info("%s %s", self._name, "muted" if muted else "answering again")

    def hang_up(self, seconds: float) -> None:
        """Close the pseudo-terminal, as if the adapter were pulled out, and open a new
        one under the same :attr:`port` after ``seconds`` (needs ``stable_name``)."""
        if self._link_dir is None:
            raise ValueError(f"the {self._name}'s port {self.port} has no stable name to "
                             "come back under; it cannot be hung up")
        seconds = float(seconds)
        if not 0.0 <= seconds <= 60.0:
            raise ValueError(f"hang-up time must be in [0, 60] s, got {seconds!r}")
        with self._io_lock:
            if self._master >= 0:
                self._close_pty()
                os.unlink(self.port)
            self._hung_up_until = time.monotonic() + seconds
        log.info("%s: port %s closed for %g s", self._name, self.port, seconds)

    # --- life cycle --------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name=f"sim-{self._name}", daemon=True)
        self._thread.start()
        log.info("%s on %s", self._name, self.port)

    def stop(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(2.0)
        with self._io_lock:
            self._close_pty()
        if self._link_dir is not None:
            shutil.rmtree(self._link_dir, ignore_errors=True)

    def inject_to_host(self, data: bytes) -> None:
        """Write raw bytes towards the host, as line noise from the device would arrive."""
        self._write(bytes(data))

    def inject_to_gripper(self, data: bytes) -> None:
        """Process raw bytes as if the host had sent them."""
        self._receive(bytes(data))

    # --- I/O ---------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        if self._muted.is_set() or self._master < 0:
            return
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            log.warning("%s: write failed: %s", self._name, exc)
            return
        if n < len(data):
            self.dropped_bytes += len(data) - n
            log.warning("%s: host not reading, %d bytes dropped", self._name, len(data) - n)

    def _read(self) -> bytes:
        with self._io_lock:
            if self._master < 0:
                if self._hung_up_until and time.monotonic() >= self._hung_up_until:
                    self._hung_up_until = 0.0
                    self._open_pty()
                    self._point_link()
                    log.info("%s: port %s back (%s)", self._name, self.port, self.tty_name)
                return b""
            master = self._master
        try:
            ready, _, _ = select.select([master], [], [], STEP_S if self._moving() else 0.05)
        except (OSError, ValueError):
            return b""
        if not ready:
            return b""
        try:
            return os.read(master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            log.warning("%s: read failed: %s", self._name, exc)
            time.sleep(0.05)
            return b""

    def _loop(self) -> None:
        last = time.monotonic()
        while not self._quit.is_set():
            data = self._read()
            if self._master < 0:
                time.sleep(STEP_S)
            if data and not self._muted.is_set():
                self._receive(data)
            now = time.monotonic()
            if self._muted.is_set():
                last = now  # no power: the model does not move
                continue
            try:
                self._step(now - last)
            except Exception:  # the device thread must survive anything
                log.exception("%s: model step failed", self._name)
            last = now
