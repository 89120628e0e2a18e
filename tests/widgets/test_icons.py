"""The assets: found through importlib.resources, the PNG sizes rendered from the SVG."""

from __future__ import annotations

import configparser
from importlib import resources

import numpy as np
from PySide6 import QtGui

from widgets.icons import APP_ICON_SIZES, app_icon, asset, icon, render_svg
from widgets.status import STATE_COLOURS


def _rgba(img: QtGui.QImage) -> np.ndarray:
    img = img.convertToFormat(QtGui.QImage.Format.Format_RGBA8888)
    return np.frombuffer(img.constBits(), np.uint8).reshape(img.height(), img.width(), 4).copy()


def test_the_committed_png_sizes_are_the_svg_rendered(qapp):
    svg = asset("gripsight.svg")
    for n in APP_ICON_SIZES:
        png = QtGui.QImage(str(asset(f"icons/hicolor/{n}x{n}/apps/gripsight.png")))
        assert (png.width(), png.height()) == (n, n)
        diff = np.abs(_rgba(png).astype(int) - _rgba(render_svg(str(svg), n)).astype(int))
        assert diff.mean() < 1.0, f"{n}x{n} differs from the SVG: run make icons"
    assert app_icon().availableSizes() and not app_icon().pixmap(256, 256).isNull()


def test_the_desktop_entry_starts_gripsight_with_its_icon():
    entry = configparser.ConfigParser(interpolation=None)
    entry.optionxform = str
    entry.read_string(asset("gripsight.desktop").read_text(encoding="utf-8"))
    e = entry["Desktop Entry"]
    assert (e["Type"], e["Exec"], e["Icon"], e["Name"]) == ("Application", "gripsight",
                                                            "gripsight", "Gripsight")


def test_every_named_icon_is_there(qapp):
    for name in ["stop", *(f"status-{s}" for s in STATE_COLOURS)]:
        assert not icon(name).pixmap(16, 16).isNull(), name
    assert resources.files("assets").joinpath("gripsight.svg").is_file()
