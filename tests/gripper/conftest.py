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

    def close(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            self.master = -1


@pytest.fixture
def silent_pty():
    p = SilentPty()
    yield p
    p.close()
