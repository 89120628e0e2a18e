"""The last check before a motion is sent: finite, inside the box, speed in (0, cap]."""

from __future__ import annotations

import doctest
import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.geometry import Pose
from services.robot import safety
from services.robot.safety import UnsafeTarget, check_target

BOX = {"workspace_min": (150.0, -400.0, 40.0), "workspace_max": (750.0, 400.0, 700.0),
       "max_speed": 250.0}


def test_doctest():
    assert doctest.testmod(safety).failed == 0


def test_safe_targets_pass_including_the_bounds():
    check_target(Pose(450, 0, 400, 180, 0, 0), 100.0, **BOX)
    check_target(Pose(150, -400, 40, 0, 0, 0), 250.0, **BOX)   # every bound is inclusive
    check_target((750, 400, 700, -180, 90, 360), 0.001, **BOX)


@pytest.mark.parametrize("pose, speed, words", [
    ((450, 0, math.nan, 180, 0, 0), 100, "target z = nan is not a finite number"),
    ((450, 0, 400, 180, math.inf, 0), 100, "target ry = inf is not a finite number"),
    ((149.999, 0, 400, 0, 0, 0), 100, "x = 149.999 mm is outside the workspace [150.000, 750.000]"),
    ((450, 400.5, 400, 0, 0, 0), 100, "y = 400.500 mm is outside"),
    ((450, 0, 39, 0, 0, 0), 100, "z = 39.000 mm is outside the workspace [40.000, 700.000]"),
    ((450, 0, 400, 0, 0, 0), 0, "speed = 0 mm/s must be positive"),
    ((450, 0, 400, 0, 0, 0), -5, "speed = -5 mm/s must be positive"),
    ((450, 0, 400, 0, 0, 0), 250.5, "speed = 250.5 mm/s is above the cap of 250 mm/s"),
    ((450, 0, 400, 0, 0, 0), math.inf, "speed = inf mm/s is not a finite number"),
    ((450, 0, 400, 0, 0, 0), "fast", "speed must be a number in mm/s, got 'fast'"),
    ((450, 0, 400), 100, "6 values"),
    ("home", 100, "Pose or 6 numbers"),
    (None, 100, "Pose or 6 numbers"),
])
def test_unsafe_is_refused_naming_the_value(pose, speed, words):
    with pytest.raises(UnsafeTarget, match=re.escape(words)):
        check_target(pose, speed, **BOX)


def test_unsafe_target_is_a_value_error():
    assert issubclass(UnsafeTarget, ValueError)


def test_bad_box_is_refused():
    with pytest.raises(UnsafeTarget, match="workspace is empty along y"):
        check_target((450, 0, 400, 0, 0, 0), 10, workspace_min=(0, 10, 0),
                     workspace_max=(1000, -10, 1000), max_speed=100)
    with pytest.raises(UnsafeTarget, match="workspace_min must be 3 finite numbers"):
        check_target((450, 0, 400, 0, 0, 0), 10, workspace_min=(0, math.nan, 0),
                     workspace_max=(1000, 10, 1000), max_speed=100)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(st.tuples(finite, finite, finite, finite, finite, finite), finite)
def test_accepted_means_inside(pose, speed):
    try:
        check_target(pose, speed, **BOX)
    except UnsafeTarget:
        return
    lo, hi = BOX["workspace_min"], BOX["workspace_max"]
    assert all(a <= v <= b for v, a, b in zip(pose[:3], lo, hi, strict=True))
    assert 0 < speed <= BOX["max_speed"]
