"""Pick-and-place acceptance run: N headless cycles on the simulated cell.

Each cycle is a new seeded scene (the yellow clip placed at random among the white clip
and the distractors); the sequence identifies, measures, picks and places it exactly
as the console would. Prints the success count (object left within 5 mm of the place
position), the median cycle time, the worst place error, and how far beyond the object's
true width the fingers stayed open on it (0 when the grasp closed across its short side),
measured here; nothing is asserted. ``--teach-turn`` and ``--teach-margin`` teach the
model from a loose box around a turned object, as an operator may draw it.

    .venv/bin/python benchmarks/pick_cycles.py --cycles 100 --seed 1000
    .venv/bin/python benchmarks/pick_cycles.py --cycles 20 --teach-turn 35 --teach-margin 0.25

By default it works in a fresh temporary data directory (so it calibrates the
simulated camera and teaches the model itself, as a first run would); pass
``--data-dir`` to use an existing one.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000, help="scene seed of the first cycle")
    ap.add_argument("--model", default="yellow_clip")
    ap.add_argument("--data-dir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None, help="also write every cycle here")
    ap.add_argument("--scene", choices=("paper", "border", "yellow4"), default="paper",
                    help="scene layout of the simulated cell")
    ap.add_argument("--teach-turn", type=float, default=0.0, metavar="DEG",
                    help="teach with the object turned this far from the image axes")
    ap.add_argument("--teach-margin", type=float, default=None, metavar="FRACTION",
                    help="teach with a loose box: the object's bounding box grown by this "
                         "fraction (default: a tight box inside the object's top face)")
    args = ap.parse_args(argv)

    tmp = None
    if args.data_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="gripsight-bench-")
        args.data_dir = Path(tmp.name)
    os.environ["GRIPSIGHT_DATA_DIR"] = str(args.data_dir)
    os.environ.setdefault("GRIPSIGHT_CONFIG_DIR", str(args.data_dir / "config"))

    import io

    from app.headless_pick import pick_on_sim
    from services.settings import load_settings

    settings, problems = load_settings()
    for p in problems:
        print(f"settings: {p}", file=sys.stderr)
    buf = io.StringIO()
    t0 = time.monotonic()
    code = pick_on_sim(settings, args.model, seed=args.seed, cycles=args.cycles, as_json=True,
                       out=buf, teach_turn_deg=args.teach_turn, teach_margin=args.teach_margin,
                       layout=args.scene)
    wall = time.monotonic() - t0
    doc = json.loads(buf.getvalue()) if buf.getvalue().strip() else None
    if doc is None:
        print(f"no result (exit code {code})", file=sys.stderr)
        return 1
    if args.json is not None:
        args.json.write_text(json.dumps(doc, indent=2))
    s = doc["summary"]
    for note in doc["notes"]:
        print(note)
    for c in doc["cycles"]:
        if not c["placed_within_tolerance"]:
            print(f"cycle {c['cycle'] + 1} (scene {c['scene_seed']}): {c['result']} "
                  f"{c['failed_step'] or ''} {c['error']} place error {c['place_error_mm']}")
    print(f"cycles: {s['cycles']} (scene seeds {args.seed}..{args.seed + s['cycles'] - 1}), "
          f"wall time {wall:.0f} s")
    print(f"succeeded (object within {s['place_tolerance_mm']:g} mm of the place position): "
          f"{s['succeeded']} / {s['cycles']}")
    print(f"median cycle time: {s['median_cycle_time_s']} s (max {s['max_cycle_time_s']} s)")
    print(f"worst place error: {s['worst_place_error_mm']} mm (median "
          f"{s['median_place_error_mm']} mm)")
    print(f"3-D position error vs truth: median {s['median_position_error_mm']} mm, worst "
          f"{s['worst_position_error_mm']} mm")
    print(f"fingers' opening on the held object beyond its true width: median "
          f"{s['median_opening_over_width_mm']} mm, worst {s['worst_opening_over_width_mm']} mm")
    print(f"failures by step: {s['failures_by_step'] or 'none'}")
    print(f"baselines chosen: {s['baselines_chosen']}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
