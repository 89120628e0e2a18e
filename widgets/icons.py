"""The console's icons, read from the ``assets`` package through importlib.resources.

``app_icon()`` is the window and desktop icon (the SVG plus the PNG sizes a desktop
picks from), ``icon("stop")`` a named icon of ``assets/icons/``. The PNG sizes are
rendered from the SVG by :func:`render_app_icon` (``make icons``), so they never drift
from it; a test checks the committed ones.
"""

from __future__ import annotations

import contextlib
from importlib import resources
from pathlib import Path

from PySide6 import QtCore, QtGui, QtSvg

__all__ = ["APP_ICON_SIZES", "asset", "app_icon", "icon", "render_app_icon", "render_svg"]

APP_ICON_SIZES = (16, 24, 32, 48, 64, 128, 256)  # the hicolor theme's usual sizes


def asset(name: str):
    """A file of the ``assets`` package (a Traversable; ``str()`` of it is a path for a
    normal install), raising FileNotFoundError naming what is missing."""
    f = resources.files("assets").joinpath(*name.split("/"))
    if not f.is_file():
        raise FileNotFoundError(f"asset {name!r} is not in the installed assets package "
                                f"({resources.files('assets')})")
    return f


# Qt reads icons by file name, lazily: a file extracted from a zipped install must stay
# for the process (for a normal install as_file gives the installed file itself).
_extracted = contextlib.ExitStack()


def _path(name: str) -> str:
    return str(_extracted.enter_context(resources.as_file(asset(name))))


def app_icon() -> QtGui.QIcon:
    """Gripsight's icon: every PNG size, and the SVG for any other size."""
    ic = QtGui.QIcon()
    for n in APP_ICON_SIZES:
        ic.addFile(_path(f"icons/hicolor/{n}x{n}/apps/gripsight.png"), QtCore.QSize(n, n))
    ic.addFile(_path("gripsight.svg"))
    return ic


def icon(name: str) -> QtGui.QIcon:
    """The icon ``assets/icons/<name>.svg`` (``"stop"``, ``"status-connected"``, ...)."""
    return QtGui.QIcon(_path(f"icons/{name}.svg"))


def render_svg(svg: str | Path, size: int) -> QtGui.QImage:
    """The SVG drawn at ``size`` x ``size`` px on a transparent ARGB image."""
    renderer = QtSvg.QSvgRenderer(str(svg))
    if not renderer.isValid():
        raise ValueError(f"{svg} is not an SVG Qt can draw")
    img = QtGui.QImage(size, size, QtGui.QImage.Format.Format_ARGB32_Premultiplied)
    img.fill(QtCore.Qt.GlobalColor.transparent)
    p = QtGui.QPainter(img)
    p.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
    renderer.render(p)
    p.end()
    return img


def render_app_icon(assets_dir: str | Path) -> list[Path]:
    """Write ``icons/hicolor/NxN/apps/gripsight.png`` for every size from
    ``gripsight.svg`` in ``assets_dir``; returns the files written."""
    root = Path(assets_dir)
    out = []
    for n in APP_ICON_SIZES:
        f = root / "icons" / "hicolor" / f"{n}x{n}" / "apps" / "gripsight.png"
        f.parent.mkdir(parents=True, exist_ok=True)
        if not render_svg(root / "gripsight.svg", n).save(str(f), "PNG", 9):
            raise OSError(f"could not write {f}")
        out.append(f)
    return out


if __name__ == "__main__":  # make icons
    import sys

    app = QtGui.QGuiApplication.instance() or QtGui.QGuiApplication(sys.argv[:1])
    for f in render_app_icon(sys.argv[1] if len(sys.argv) > 1 else "assets"):
        print(f"wrote {f} ({f.stat().st_size} bytes)")
