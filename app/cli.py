"""The ``gripsight`` command: the console by default, and headless subcommands.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``, so the command line is wired in this one table.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from services.about import gripsight_version

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "console": ("app.console", "open the operator console (the default)"),
    "sim": ("services.sim.cli", "run the simulated cell (robot TCP, gripper pty, camera stream)"),
    "teach": ("app.headless_vision", "teach a model from an image and a box"),
    "identify": ("app.headless_vision", "identify taught models in an image"),
    "accuracy": ("app.headless_accuracy", "the paper's 3-D accuracy experiment on the simulated cell"),
    "calibrate": ("app.headless_calibrate", "camera and hand-eye calibration on the simulated cell"),
    "pick": ("app.headless_pick", "one pick-and-place cycle, headless"),
    "serve": ("app.serve", "the cell without windows, driven over OPC UA (a line controller)"),
    "screenshot": ("app.console", "start the console, grab its window to a PNG, and exit"),
}


#: The thread policy (services.thread_policy) of each command; the rest are "headless".
_THREAD_ROLE = {"console": "console", "screenshot": "console", "sim": "sim"}


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, help_) in COMMANDS.items():
        try:
            found = importlib.util.find_spec(mod) is not None
        except ModuleNotFoundError:
            found = False
        if found:
            out[name] = (mod, help_)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gripsight",
        description="Operator console for vision-guided picking with an eye-in-hand camera.")
    parser.add_argument("--version", action="version", version=f"gripsight {gripsight_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in _available().items():
        p = sub.add_parser(name, help=help_, description=help_)
        m = importlib.import_module(mod)
        adder = getattr(m, f"add_{name}_arguments", None) or m.add_arguments
        adder(p)
        p.set_defaults(_module=mod, _command=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv == ["--version"]:  # without importing every command's module
        print(f"gripsight {gripsight_version()}")
        return 0
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["console", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    from services import thread_policy

    thread_policy.apply(_THREAD_ROLE.get(args._command, "headless"))
    m = importlib.import_module(args._module)
    runner = getattr(m, f"run_{args._command}", None) or m.run
    return int(runner(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
