"""A command sent to a device and not finished yet, shared by the robot and gripper links.

A :class:`PendingCommand` is the caller's handle on one request. It moves through::

    pending --accepted()--> accepted --done(result)--> done
       \\                       \\
        `------------------------`--failed(reason)--> failed

``done`` and ``failed`` are terminal and mutually exclusive: whatever happens later
(a late reply, a second timeout, link loss) is ignored, so a caller sees exactly one
outcome. A command refused before anything is sent fails through a zero-time timer,
so the caller can connect to ``failed`` after the call returns.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict

from PySide6 import QtCore

__all__ = ["PendingCommand", "CommandTable", "PENDING", "ACCEPTED", "DONE", "FAILED"]

PENDING, ACCEPTED, DONE, FAILED = "pending", "accepted", "done", "failed"


class PendingCommand(QtCore.QObject):
    """One request to a device: its id, its kind and, in time, its outcome.

    Parameters
    ----------
    id : int
        The id (robot) or sequence number (gripper) written on the wire.
    kind : str
        The command, in the protocol's words: ``"MOVEL"``, ``"POSE"``, ``"CLOSE"``, ...
    parent : QObject, optional

    Signals
    -------
    accepted()
        The device took the command (robot ``OK`` of a motion, gripper ``ACK``).
    done(object)
        The command finished; the result depends on the kind (a Pose, a Status, ...).
    failed(str)
        The command was refused, timed out or its link was lost; the reason names what
        arrived (or what did not).
    """

    accepted = QtCore.Signal()
    done = QtCore.Signal(object)
    failed = QtCore.Signal(str)

    def __init__(self, id: int, kind: str, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self._id = int(id)
        self._kind = str(kind)
        self._state = PENDING
        self._result: object = None
        self._reason = ""
        self.timer = QtCore.QTimer(self)
        self.timer.setSingleShot(True)
        self.payload: object = None  # what the link needs to finish it (e.g. the target)
        self.sent_at = -math.inf  # monotonic time it went in flight (CommandTable.add)

    def __repr__(self) -> str:
        return f"<PendingCommand {self._kind} #{self._id} {self._state}>"

    @property
    def id(self) -> int:
        return self._id

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def state(self) -> str:
        """``"pending"``, ``"accepted"``, ``"done"`` or ``"failed"``."""
        return self._state

    @property
    def finished(self) -> bool:
        return self._state in (DONE, FAILED)

    @property
    def result(self) -> object:
        """The value ``done`` carried (None until done)."""
        return self._result

    @property
    def reason(self) -> str:
        """The reason ``failed`` carried ("" unless failed)."""
        return self._reason

    # --- used by the links --------------------------------------------------------------
    def mark_accepted(self) -> bool:
        if self._state != PENDING:
            return False
        self._state = ACCEPTED
        self.accepted.emit()
        return True

    def mark_done(self, result: object = None) -> bool:
        if self.finished:
            return False
        self.timer.stop()
        self._state, self._result = DONE, result
        self.done.emit(result)
        return True

    def mark_failed(self, reason: str) -> bool:
        if self.finished:
            return False
        self.timer.stop()
        self._state, self._reason = FAILED, reason
        self.failed.emit(reason)
        return True

    def fail_soon(self, reason: str) -> None:
        """Fail from the event loop, after the caller had a chance to connect.

        The state changes at once (the command is already refused); only the signal
        waits for the event loop.
        """
        self.timer.stop()
        self._state, self._reason = FAILED, reason
        QtCore.QTimer.singleShot(0, self, lambda: self.failed.emit(reason))


class CommandTable:
    """A link's commands in flight, by wire id, and the kinds of the last ones that ended.

    Remembering ended ids lets a link tell a late reply (to a command that timed out or
    failed) from a reply to an id it never sent. The table also keeps when the link
    last heard from the device (:meth:`heard`), so a timed-out command tells a silent
    device from one that only ignored it (:meth:`unheard_since_sent`).

    Parameters
    ----------
    retired_kept : int
        How many ended ids to remember.
    """

    def __init__(self, retired_kept: int) -> None:
        self._pending: dict[int, PendingCommand] = {}
        self._retired: OrderedDict[int, str] = OrderedDict()
        self._kept = int(retired_kept)
        self._last_heard = -math.inf

    def __len__(self) -> int:
        return len(self._pending)

    def __contains__(self, cid: int) -> bool:
        return cid in self._pending

    def add(self, cmd: PendingCommand) -> None:
        """Track ``cmd`` under its id (a reused id is no longer a retired one), in flight
        from now (the link writes it next)."""
        self._pending[cmd.id] = cmd
        self._retired.pop(cmd.id, None)
        cmd.sent_at = time.monotonic()

    def heard(self) -> None:
        """The device has just sent bytes, or the link has just (re)connected."""
        self._last_heard = time.monotonic()

    def unheard_since_sent(self, cmd: PendingCommand) -> bool:
        """True when nothing at all came from the device since ``cmd`` went in flight:
        the device is silent, not just ignoring this command."""
        return self._last_heard < cmd.sent_at

    def get(self, cid: int) -> PendingCommand | None:
        return self._pending.get(cid)

    def release(self, cmd: PendingCommand) -> bool:
        """Stop tracking ``cmd`` and remember its id; False if it was not tracked."""
        if self._pending.get(cmd.id) is not cmd:
            return False
        del self._pending[cmd.id]
        self._retire(cmd)
        return True

    def drain(self) -> list[PendingCommand]:
        """Every tracked command, now released (for failing them all on link loss)."""
        cmds, self._pending = list(self._pending.values()), {}
        for cmd in cmds:
            self._retire(cmd)
        return cmds

    def retired_kind(self, cid: int) -> str | None:
        """The kind of the ended command with this id, if it is still remembered."""
        return self._retired.get(cid)

    def _retire(self, cmd: PendingCommand) -> None:
        self._retired[cmd.id] = cmd.kind
        while len(self._retired) > self._kept:
            self._retired.popitem(last=False)
