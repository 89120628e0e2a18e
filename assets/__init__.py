"""What the console shows that is not code: the application icon (``gripsight.svg`` and
its PNG sizes under ``icons/hicolor/``), the Linux desktop entry ``gripsight.desktop``,
and the icons of the Stop buttons and the status indicators under ``icons/``.

Package data: an installed ``gripsight`` finds them through :mod:`importlib.resources`
(``importlib.resources.files("assets")``), see :mod:`widgets.icons`.
"""
