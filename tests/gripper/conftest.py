"""Gripper link fixtures: links that are always closed, and a silent pseudo-terminal."""

from __future__ import annotations

import dataclasses
import os
import tty

import pytest

from services.gripper.link import GripperLink
from services.settings import GripperSettings


@pytest.fixture
def make_link():
    """``make_link(**settings_overrides)`` -> GripperLink without status polling; closed after."""
    links = []

    def _make(*, poll_status_hz=None, **overrides):
        link = GripperLink(dataclasses.replace(GripperSettings(), **overrides),
                           poll_status_hz=poll_status_hz, reopen_max_s=0.4)
        links.append(link)
        return link

    yield _make
    for link in links:
        link.close()


class SilentPty:
    """A pseudo-terminal whose far end never answers: ``name`` to open, ``read()`` what came."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.name = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(self.master, False)
        self._seen = b""

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def peek(self) -> bytes:
        """Everything read so far (reads what has come since)."""
        self._seen += self.read()
        return self._seen

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def answer_handshake(self) -> None:
        """Answer the link's handshake (its first STATUS) with an open, empty status, and
        forget what was read, so that ``peek()`` shows only what comes after."""
        from services.gripper import protocol as gp

        data = self.peek()
        start = data.find(b"$STATUS")
        end = data.find(b"\n", start)
        if start < 0 or end < 0:
            raise AssertionError(f"no STATUS from the link yet, only {data!r}")
        hello = gp.decode_command(data[start:end + 1])
        self.write(gp.encode(gp.Status(hello.seq, 85.0, 0.0, False, 0, "OPEN")))
        self._seen = data[end + 1:]

    def close(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            self.master = -1


@pytest.fixture
def silent_pty():
    p = SilentPty()
    yield p
    p.close()
