"""Several simulated cells driven at once over OPC UA: picks per minute, call latency,
failures and CPU per cell, for 1, 2 and 4 cells.

Each cell is a real ``gripsight serve --sim`` process (its own simulated cell, links,
capture, vision and OPC UA server, on its own loopback port), as a line would run them.
A line controller (asyncua, this process) drives every cell at the same time through
``--picks`` objects: for each, the cell's simulated scene is reset through its control
port (set-up, not a robot command), then ``Identify``, ``Measure`` and ``Pick`` to the
place position are called, each timed from the client. CPU per cell is the user+system
time of the cell's process tree (service and simulator) over the run, divided by the
run's wall time (1.0 = one core busy). Prints figures; asserts nothing.

    .venv/bin/python benchmarks/cells.py --cells 1 2 4 --picks 4

The machine's load average is printed beside the figures: other work on the machine
slows every cell.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

NS = "urn:gripsight:cell"
CLIENT = {"timeout": 180, "watchdog_intervall": 180}
_TICK = os.sysconf("SC_CLK_TCK")


def _tree_cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` and its live descendants (Linux /proc)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            stat = Path(f"/proc/{p}/stat").read_text()
            fields = stat.rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / _TICK
            for task in Path(f"/proc/{p}/task").iterdir():
                kids = (task / "children").read_text().split()
                todo.extend(int(k) for k in kids)
        except (OSError, ValueError, IndexError):
            continue
    return total


def _pct(values, q):
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def prepare_data(root: Path) -> Path:
    """A data directory with a calibration and the taught yellow clip (made once)."""
    data = root / "data"
    if (data / "models").is_dir() and (data / "camera.yaml").is_file():
        return data
    env = dict(os.environ, GRIPSIGHT_DATA_DIR=str(data),
               GRIPSIGHT_CONFIG_DIR=str(root / "config"))
    import subprocess

    print("preparing: headless calibration and teaching on the simulated cell (once)…",
          flush=True)
    subprocess.run([sys.executable, "-m", "app.cli", "pick", "yellow_clip", "--sim"], env=env,
                   check=True, stdout=subprocess.DEVNULL)
    return data


async def drive(cell, idx_seed: int, picks: int, model: str, place) -> dict:
    from asyncua import Client

    out = {"identify_s": [], "measure_s": [], "pick_s": [], "picks_ok": 0, "failures": [],
           "wall_s": 0.0}
    async with Client(cell.endpoint, **CLIENT) as c:
        idx = await c.get_namespace_index(NS)
        root = await c.nodes.objects.get_child(f"{idx}:Gripsight")
        t0 = time.monotonic()
        for i in range(picks):
            await asyncio.to_thread(cell.sim.control, "home")
            await asyncio.to_thread(cell.sim.control, "scene", seed=idx_seed * 1000 + i)
            for key, args in (("identify_s", ("Identify", model)),
                              ("measure_s", ("Measure", model)),
                              ("pick_s", ("Pick", model, *place))):
                t = time.monotonic()
                try:
                    res = await root.call_method(f"{idx}:{args[0]}", *args[1:])
                except Exception as exc:  # a refusal or a lost connection is a failure
                    out["failures"].append(f"{args[0]}: {type(exc).__name__}: {exc}")
                    break
                out[key].append(time.monotonic() - t)
                if key == "identify_s" and not res[0]:
                    out["failures"].append("Identify: not found")
                    break
                if key == "measure_s" and res[6] != "success":
                    out["failures"].append(f"Measure: {res[6]} at {res[7]}")
                    break
                if key == "pick_s":
                    if res[0] == "success":
                        out["picks_ok"] += 1
                    else:
                        out["failures"].append(f"Pick: {res[0]} at {res[1]}")
        out["wall_s"] = time.monotonic() - t0
    return out


def run_cells(n: int, data: Path, root: Path, picks: int, model: str, place) -> dict:
    from services.cell.process import CellProcess

    env = dict(os.environ, GRIPSIGHT_DATA_DIR=str(data),
               GRIPSIGHT_CONFIG_DIR=str(root / "config"))
    t = time.monotonic()
    with ThreadPoolExecutor(n) as pool:
        cells = list(pool.map(lambda i: CellProcess.start(
            "--sim", "--seed", str(i + 1), "--endpoint", "opc.tcp://127.0.0.1:0",
            "--log-level", "WARNING", env=env, log_path=root / f"serve-{n}-{i}.log",
            timeout_s=240), range(n)))
    start_s = time.monotonic() - t
    try:
        cpu0 = [_tree_cpu_s(c.pid) for c in cells]
        t0 = time.monotonic()

        async def all_cells():
            return await asyncio.gather(*(drive(c, i + 1, picks, model, place)
                                          for i, c in enumerate(cells)))
        results = asyncio.run(all_cells())
        wall = time.monotonic() - t0
        cpu = [(_tree_cpu_s(c.pid) - c0) / wall for c, c0 in zip(cells, cpu0, strict=True)]
    finally:
        for c in cells:
            c.terminate()
    ident = [v for r in results for v in r["identify_s"]]
    meas = [v for r in results for v in r["measure_s"]]
    picks_ok = sum(r["picks_ok"] for r in results)

    def ms(v):
        return None if v is None else round(v * 1000)
    return {"cells": n, "start_s": round(start_s, 1), "wall_s": round(wall, 1),
            "picks_ok": picks_ok, "picks_tried": n * picks,
            "picks_per_min": round(picks_ok / wall * 60, 2),
            "picks_per_min_per_cell": round(picks_ok / wall * 60 / n, 2),
            "identify_ms_median": ms(_pct(ident, 0.5)), "identify_ms_p95": ms(_pct(ident, 0.95)),
            "measure_ms_median": ms(_pct(meas, 0.5)), "measure_ms_p95": ms(_pct(meas, 0.95)),
            "pick_call_s_median": round(statistics.median(v for r in results
                                                          for v in r["pick_s"]), 2)
            if any(r["pick_s"] for r in results) else None,
            "failures": [f for r in results for f in r["failures"]],
            "cpu_per_cell_cores": [round(v, 2) for v in cpu],
            "load_average": os.getloadavg()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--picks", type=int, default=4, help="objects picked per cell")
    ap.add_argument("--model", default="yellow_clip")
    ap.add_argument("--place", nargs=3, type=float, default=(420.0, 230.0, 0.0))
    ap.add_argument("--work-dir", type=Path, default=None,
                    help="keep the calibration and model here between runs")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    tmp = None
    if args.work_dir is None:
        tmp = tempfile.mkdtemp(prefix="gripsight-cells-")
        args.work_dir = Path(tmp)
    args.work_dir.mkdir(parents=True, exist_ok=True)
    try:
        data = prepare_data(args.work_dir)
        rows = []
        for n in args.cells:
            print(f"load average before {n} cell(s): {os.getloadavg()}", flush=True)
            row = run_cells(n, data, args.work_dir, args.picks, args.model, args.place)
            rows.append(row)
            print(json.dumps(row), flush=True)
        print("\ncells  picks/min  per cell  identify ms med/p95  measure ms med/p95  "
              "failures  CPU/cell (cores)  load avg (1, 5, 15 min)")
        for r in rows:
            print(f"{r['cells']:>5}  {r['picks_per_min']:>9}  {r['picks_per_min_per_cell']:>8}  "
                  f"{r['identify_ms_median']!s:>8}/{r['identify_ms_p95']!s:<10} "
                  f"{r['measure_ms_median']!s:>8}/{r['measure_ms_p95']!s:<9} "
                  f"{len(r['failures']):>8}  {r['cpu_per_cell_cores']!s:>16}  "
                  f"{tuple(round(v, 1) for v in r['load_average'])}")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
