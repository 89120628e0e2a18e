"""Identification in a child process: the same ``identify`` call, without the GIL.

In the console, the vision thread and the GUI thread share one interpreter. SURF makes
hundreds of short OpenCV/numpy calls per frame; each gives the GIL up and must wait to
take it back behind the GUI thread, so on two cores vision ran at ~4 Hz (45 ms a frame
on its own) and the camera pane lost frames. Here the vision thread only sends the
frame down a pipe and waits on it, which holds no GIL, and the work runs in a process
of its own.

The child is ``python -m services.vision.remote`` talking over its stdin and stdout
(length-prefixed pickles). It is not a ``multiprocessing`` child: forking a process
that runs Qt threads is unsafe, and ``spawn`` re-imports the parent's main script, which
for a script without a ``__main__`` guard would start a second console.
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from collections.abc import Sequence
from types import MappingProxyType

import numpy as np

from services import thread_policy
from services.vision.features import DetectorSettings
from services.vision.results import Identification

__all__ = ["RemoteIdentifier", "VisionProcessError"]


class VisionProcessError(RuntimeError):
    """The identification process failed or ended; the message says how."""


_HEADER = struct.Struct("!Q")


def _send(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _recv(stream):
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError("the other end closed the pipe")
    (n,) = _HEADER.unpack(head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("the other end closed the pipe mid-message")
    return pickle.loads(data)


def _serve(inp, out) -> None:  # runs in the child
    from services import thread_policy
    from services.vision.identify import Identifier

    # The parent set the BLAS variables before numpy loaded (child_env); this also
    # limits OpenCV and any pool that ignored them.
    thread_policy.apply("vision")
    identifier = None
    while True:
        try:
            msg = _recv(inp)
        except EOFError:
            return
        kind = msg[0]
        if kind == "quit":
            return
        try:
            if kind == "detector":
                identifier = Identifier((), detector=msg[1])
                _send(out, (True, None))
            elif kind == "threads":
                _send(out, (True, thread_policy.in_force()))
            elif kind == "models":
                identifier.set_models(msg[1])
                _send(out, (True, None))
            else:
                res = identifier.identify(msg[1], back_projections=msg[2])
                _send(out, (True, (res.detections, res.frame_features, res.frame_shape,
                                   res.detector, res.timings, dict(res.back_projections))))
        except Exception as exc:  # reported to the parent, the child carries on
            _send(out, (False, f"{type(exc).__name__}: {exc}"))


class RemoteIdentifier:
    """An :class:`~services.vision.identify.Identifier` in a child process.

    Parameters
    ----------
    detector : DetectorSettings, optional
        As for ``Identifier``.

    Notes
    -----
    One caller at a time (the vision worker's thread). Call :meth:`close` when done;
    a child whose parent dies ends when its pipe closes.
    """

    def __init__(self, detector: DetectorSettings | None = None) -> None:
        self._detector = detector
        self._models: tuple = ()
        self._proc: subprocess.Popen | None = None
        self._start()

    def _start(self) -> None:
        env = {**thread_policy.child_env("vision"), "PYTHONUNBUFFERED": "1"}
        self._proc = subprocess.Popen([sys.executable, "-m", "services.vision.remote"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      env=env, close_fds=True)
        self._request(("detector", self._detector))
        if self._models:
            self._request(("models", self._models))

    def _request(self, msg):
        proc = self._proc
        try:
            _send(proc.stdin, msg)
            ok, payload = _recv(proc.stdout)
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError) as exc:
            code = proc.poll()
            self._discard()
            raise VisionProcessError(f"the vision process ended (exit code {code}): "
                                     f"{exc}") from None
        if not ok:
            raise VisionProcessError(payload)
        return payload

    def _discard(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        for stream in (proc.stdin, proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def thread_state(self) -> dict:
        """The vision process's own report of its threads (``thread_policy.in_force``)."""
        if self._proc is None:
            self._start()
        return self._request(("threads",))

    def set_models(self, models: Sequence) -> None:
        """Identify these models from the next frame on."""
        self._models = tuple(models)
        if self._proc is None:
            self._start()
        else:
            self._request(("models", self._models))

    def identify(self, image: np.ndarray, *, back_projections: bool = False) -> Identification:
        """As ``Identifier.identify``; a child that died is restarted for the next call."""
        if self._proc is None:
            self._start()
        dets, feats, shape, det, timings, bps = self._request(
            ("identify", image, bool(back_projections)))
        return Identification(dets, feats, shape, det, timings, MappingProxyType(bps))

    def close(self) -> None:
        """Ask the child to end, then make sure it has."""
        if self._proc is not None:
            try:
                _send(self._proc.stdin, ("quit",))
                self._proc.wait(2.0)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
                pass
        self._discard()

    def __enter__(self) -> RemoteIdentifier:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__":
    # The child: requests on stdin, results on a private copy of stdout. Anything a
    # library prints goes to stderr, so it cannot corrupt the stream.
    _results = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    _serve(sys.stdin.buffer, _results)
