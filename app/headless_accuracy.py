"""``gripsight accuracy``: the paper's 3-D accuracy experiment on the simulated cell.

The experiment (calibration, teaching, ten positions, three runs) is
:func:`services.accuracy.run_experiment`; this command runs it with the settings'
baseline and prints its report as a table or JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from services.accuracy import TEACH_DEPTH_MM, format_report, position_errors, run_experiment
from services.progress import Progress
from services.settings import load_settings

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="scene, calibration and noise seed")
    parser.add_argument("--baseline", type=float, default=None,
                        help="camera move D, mm (default: the pick.baseline_mm setting)")
    parser.add_argument("--positions", type=int, default=10, help="target positions")
    parser.add_argument("--centres", choices=("identify", "truth"), default="identify",
                        help="object centres from identification (default) or from the "
                             "true projection plus noise (isolates the geometry)")
    parser.add_argument("--centre-noise", type=float, default=0.2,
                        help="noise of --centres truth, px")
    parser.add_argument("--calibration-views", type=int, default=20,
                        help="robot poses of the chessboard calibration run")
    parser.add_argument("--min-colour", type=float, default=120.0,
                        help="the taught clip's minimum colour score, 0-255, where its "
                             "teaching box scores 200 (the yellow clip scores about 190-235 "
                             "here, the white clip about 0)")
    parser.add_argument("--teach-depth", type=float, default=TEACH_DEPTH_MM,
                        help="camera height above the clip for the teach view, mm")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--no-refine", dest="refine", action="store_false",
                        help="use identification's centres as they are, without the ECC "
                             "sub-pixel alignment of the model crop")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", default=None,
                        help="also draw the errors per position of every run into a PNG "
                             "(rendered offscreen: no display needed)")
    parser.add_argument("--check", action="store_true",
                        help="exit with status 3 when a target is not met")


def run(args: argparse.Namespace) -> int:
    if args.positions < 2:
        print(f"gripsight accuracy: --positions must be >= 2, got {args.positions}")
        return 2
    if args.calibration_views < 5:
        print(f"gripsight accuracy: --calibration-views must be >= 5, got "
              f"{args.calibration_views}")
        return 2
    baseline = args.baseline if args.baseline is not None else \
        load_settings()[0].pick.baseline_mm
    if not (math.isfinite(baseline) and baseline > 0):
        print(f"gripsight accuracy: --baseline must be a positive number of mm, got {baseline}")
        return 2
    rep = run_experiment(seed=args.seed, baseline_mm=baseline, positions=args.positions,
                         centres=args.centres, centre_noise_px=args.centre_noise,
                         min_colour_score=args.min_colour, teach_depth_mm=args.teach_depth,
                         calibration_views=args.calibration_views, refine=args.refine,
                         progress=(progress := Progress(args.positions, what="position")))
    progress.close()
    print(json.dumps(rep, indent=1) if args.json else format_report(rep))
    if args.plot is not None and not _plot(rep, args.plot):
        print(f"gripsight accuracy: could not write {args.plot}", file=sys.stderr)
        return 1
    met = all(r["met"] for r in rep["runs"] if r["has_target"])
    return 3 if (args.check and not met) else 0


def _plot(rep: dict, path: Path) -> bool:
    """The errors per position of every run, drawn offscreen into ``path``."""
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6 import QtWidgets

    from widgets.accuracy_plot import AccuracyPlot

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    series = {r["name"]: position_errors(r) for r in rep["runs"] if "camera" in r}
    cal = rep["calibration"]["camera"]
    plot = AccuracyPlot(series, target_relative=rep["targets"]["max_relative_error"],
                        title=f"gripsight accuracy: {len(rep['runs'][0]['positions'])} positions, "
                              f"D = {rep['baseline_mm']:g} mm, centres from "
                              f"{'identification' if rep['centres'] == 'identify' else 'truth'}, "
                              f"calibration RMS {cal['rms_px']:.3f} px (seed {rep['seed']})")
    try:
        ok = plot.save_png(str(path))
    finally:
        plot.close()
        plot.deleteLater()
        app.processEvents()
    if ok:
        print(f"wrote {path}")
    return ok

