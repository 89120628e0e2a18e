"""The console where the operator sees it, on the live simulated cell: pane rate,
overlay rate, lag from a frame's arrival to its overlay, and the CPU of each process,
with 1 and 5 models, the arm still and jogging at 50 mm/s.

Usage::

    python benchmarks/console_rate.py [--seconds 8] [--max-fps 30] [--seed 7]
                                      [--models 1,5] [--jog-mm-s 50]

Starts the real simulator process and a Console on it (offscreen Qt unless
QT_QPA_PLATFORM is set), with the console's thread policy, exactly as ``gripsight``
wires it. Models: ``1`` is the yellow clip taught from the live frame at the home pose
(its top face boxed), then turned 30 degrees; ``5`` are the five objects of the scene
taught from rendered teaching scenes (``benchmarks/identify.py``'s models). Each phase
runs ``--seconds`` with the arm still at home, then as long with the arm jogging
+-25 mm along base y (image x) at ``--jog-mm-s``; per phase it prints:

* sim fps, pane fps: frames rendered by the sim, frames the pane showed;
* vision Hz: identification results received; overlay Hz: frames whose object
  overlay was drawn with at least one object (an identification's accepted outline
  before tracking; a tracked outline with tracking);
* lag med/p95 ms: from the arrival of the frame an overlay shows (the capture
  worker's Frame.timestamp) to the moment it was drawn (GUI thread, monotonic clock);
* CPU % of the GUI process (pane, capture, tracking), of the vision process and of the
  simulator (utime + stime from /proc over the phase; 100 % = one core), and the
  vision process's CPU ms per result;
* in-proc ms: after the phase, up to 12 of the frames identified in it identified
  again in this process, single-threaded, with the same models, CPU time per frame as
  ``benchmarks/identify.py`` measures it, and the ratio of the two;
* load average.

With tracking, a last jogging phase with 5 models reads the sim's stream a second time
(each part carries the flange pose it was rendered from), matches the console's frames
to the stream's by their pixels, and prints the tracked centres' distance to the
simulator's projected truth (top-face centre through the true camera pose); its CPU is
not reported (the second reader decodes in the GUI process).

A script: it prints figures, it asserts nothing. It runs on the code it finds first on
the path, so ``PYTHONPATH=OLD_TREE`` measures an older console ("before").
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))   # identify.py's models

# The yellow clip at (470, 50) on the table, yaw 0, seen from the home pose of the
# sim's default camera: its top face lies inside this box (x, y, w, h in pixels).
_CLIP_XY = (470.0, 50.0)
_CLIP_ROI = (287, 145, 138, 65)
_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """utime + stime of a process (all its threads), seconds; nan when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / _TICK


def _vision_pid() -> int | None:
    """The identification child of this process (python -m services.vision.remote)."""
    me = os.getpid()
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
            cmd = (p / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == me and b"services.vision.remote" in cmd:
            return int(p.name)
    return None


class _StreamReader(threading.Thread):
    """Reads the sim's MJPEG stream and keeps (JPEG, flange) of every part."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True, name="truth stream")
        self.url, self.parts, self.stop = url, [], threading.Event()

    def run(self) -> None:
        with urllib.request.urlopen(self.url, timeout=5) as r:
            while not self.stop.is_set():
                line = r.readline()
                if not line:
                    return
                if not line.startswith(b"--frame"):
                    continue
                head = {}
                while (h := r.readline().strip()):
                    k, _, v = h.decode("ascii").partition(":")
                    head[k.strip().lower()] = v.strip()
                jpeg = r.read(int(head["content-length"]))
                flange = tuple(float(v) for v in head["x-flange"].split())
                self.parts.append((jpeg, flange))


def _in_process_cpu_ms(vis, images) -> float:
    """Median CPU time (this thread) of ``Identifier.identify`` on ``images`` with the
    console's models, as benchmarks/identify.py measures it (run after the phase)."""
    import cv2
    import numpy as np
    from threadpoolctl import threadpool_limits

    from services.vision.identify import Identifier

    if not images:
        return float("nan")
    idf = Identifier(vis.worker.models(), detector=vis.detector)
    cpu, threads = [], cv2.getNumThreads()
    cv2.setNumThreads(1)   # single-threaded, as identify.py (an older tree has no policy)
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            idf.identify(images[0])
            for img in images:
                c0 = time.thread_time()
                idf.identify(img)
                cpu.append((time.thread_time() - c0) * 1e3)
    finally:
        cv2.setNumThreads(threads)
    return float(np.median(cpu))


def _signature(image):
    import cv2
    import numpy as np

    return cv2.resize(image, (80, 60), interpolation=cv2.INTER_AREA).astype(np.int16)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each phase")
    ap.add_argument("--max-fps", type=float, default=30.0, help="camera.max_fps setting")
    ap.add_argument("--seed", type=int, default=7, help="sim world seed")
    ap.add_argument("--models", default="1,5", help="model counts, comma-separated (1, 5)")
    ap.add_argument("--jog-mm-s", type=float, default=50.0, help="jog speed, mm/s")
    args = ap.parse_args(argv)

    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    os.environ["GRIPSIGHT_DATA_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    os.environ["GRIPSIGHT_CONFIG_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    try:
        from services import thread_policy
    except ImportError:   # an older tree: no thread policy
        policy = "none (this tree has no services.thread_policy)"
    else:
        state = thread_policy.apply("console")   # as app.cli does for the console
        policy = (f"console: BLAS {'/'.join(str(p['threads']) for p in state['blas'])}, "
                  f"OpenCV {state['opencv']}")
    import numpy as np
    from PySide6 import QtCore, QtWidgets

    from app.composition import Console, resolve_endpoints
    from services.geometry import Pose
    from services.settings import Settings, with_value
    from services.sim.process import SimProcess
    from services.vision.models import teach

    qapp = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            qapp.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)

    sim = SimProcess.start(seed=args.seed)
    console = None
    try:
        settings = with_value(Settings(), "camera.max_fps", args.max_fps)
        console = Console(settings, resolve_endpoints(settings, sim), sim=sim)
        console.window.show()
        console.start()
        spin(3.0)
        if console.latest() is None:
            print("console_rate: no frame from the simulated camera in 3 s", file=sys.stderr)
            return 1
        vis = console.vision
        tracking = hasattr(vis, "tracks_changed")
        vpid = _vision_pid()
        home = Pose(*settings.robot.home_pose)
        print(f"sim seed {args.seed}, camera.max_fps {args.max_fps:g}, phases of "
              f"{args.seconds:g} s, {os.cpu_count()} cores; thread policy {policy}; "
              f"tracking {'on' if tracking else 'absent'}")
        print(f"{'phase':<17} {'sim fps':>7} {'pane fps':>8} {'vision Hz':>9} "
              f"{'overlay Hz':>10} {'lag med/p95 ms':>15} {'CPU % GUI/vision/sim':>21} "
              f"{'ms CPU/result':>13} {'in-proc ms':>10} {'ratio':>6} {'load avg':>8}")

        drawn: list[tuple[float, float, int]] = []   # (frame timestamp, drawn at, objects)
        shown: list[tuple] = []                       # (frame, {model: centre}) when sampling
        sample = [False]
        if tracking:
            def on_tracks(tf) -> None:
                drawn.append((tf.timestamp, time.monotonic(), len(tf.tracks)))
                if sample[0] and tf.tracks:
                    frame = console.latest_frame
                    if frame.seq == tf.seq:
                        shown.append((_signature(frame.image),
                                      {t.model_name: t.centre for t in tf.tracks}))
            vis.tracks_changed.connect(on_tracks)
        else:
            vis.worker.identified.connect(lambda r: drawn.append(
                (r.frame.timestamp, time.monotonic(), len(r.identification.accepted))))
        elapsed: list[float] = []
        frames_seen: list = []   # frames identified in the phase, for the in-process figure

        def on_result(r) -> None:
            elapsed.append(r.elapsed_ms)
            if len(frames_seen) < 12:
                frames_seen.append(r.frame.image)
        vis.worker.identified.connect(on_result)

        jog = {"on": False, "sign": 1.0}

        def next_leg(*_):
            if not jog["on"]:
                return
            jog["sign"] = -jog["sign"]
            target = Pose(home.x, home.y + 25.0 * jog["sign"], home.z, home.rx, home.ry,
                          home.rz)
            cmd = console.robot.move_linear(target, args.jog_mm_s)
            cmd.done.connect(next_leg)

        def go_home() -> None:
            jog["on"] = False
            spin(0.2)
            console.robot.move_linear(home, 150.0)
            end = time.monotonic() + 10
            while time.monotonic() < end and (sim.truth()["moving"]
                                              or np.hypot(*(np.array(sim.truth()["flange"][:2])
                                                            - (home.x, home.y))) > 0.5):
                spin(0.1)

        def phase(name: str, jogging: bool) -> None:
            go_home()
            if jogging:
                jog["on"] = True
                next_leg()
                spin(1.0)   # up to speed
            s0 = sim.control("stats")["camera"]["frames_rendered"]
            f0, v0 = console.pane.frames_shown, vis.results_received
            c0 = (_cpu_s(os.getpid()), _cpu_s(vpid) if vpid else float("nan"), _cpu_s(sim.pid))
            drawn.clear()
            elapsed.clear()
            frames_seen.clear()
            t0 = time.monotonic()
            spin(args.seconds)
            dt = time.monotonic() - t0
            c1 = (_cpu_s(os.getpid()), _cpu_s(vpid) if vpid else float("nan"), _cpu_s(sim.pid))
            s1 = sim.control("stats")["camera"]["frames_rendered"]
            results = vis.results_received - v0
            with_objects = [d for d in drawn if d[2] > 0 and d[1] >= t0]
            lags = [1e3 * (t - ts) for ts, t, _ in with_objects]
            cpu = [100.0 * (b - a) / dt for a, b in zip(c0, c1, strict=True)]
            per_result = 1e3 * (c1[1] - c0[1]) / results if results else float("nan")
            lag = (f"{statistics.median(lags):6.1f} / {np.percentile(lags, 95):5.1f}"
                   if lags else "     – /    –")
            bench = _in_process_cpu_ms(vis, frames_seen)
            print(f"{name:<17} {(s1 - s0) / dt:7.1f} {(console.pane.frames_shown - f0) / dt:8.1f} "
                  f"{results / dt:9.1f} {len(with_objects) / dt:10.1f} {lag:>15} "
                  f"{cpu[0]:7.0f}/{cpu[1]:6.0f}/{cpu[2]:6.0f} {per_result:13.1f} "
                  f"{bench:10.1f} {per_result / bench:6.2f} {os.getloadavg()[0]:8.2f}")

        counts = [int(c) for c in args.models.split(",")]
        for count in counts:
            if count == 1:
                sim.control("place", name="yellow_clip", x=_CLIP_XY[0], y=_CLIP_XY[1],
                            yaw_deg=0.0)
                spin(1.0)
                models = [teach(console.latest().image, _CLIP_ROI, name="yellow clip",
                                detector=vis.detector)]
                sim.control("place", name="yellow_clip", x=_CLIP_XY[0], y=_CLIP_XY[1],
                            yaw_deg=30.0)
            else:
                from identify import teach_models

                sim.control("scene", seed=args.seed)   # every object in the home view
                models = teach_models(vis.detector, count)
            for old in list(vis.library_widget.models):
                vis.library.delete(old.name)
            for m in models:
                vis.library.add(m)
            vis.library_widget.reload()
            spin(1.5)
            phase(f"{count} model{'s' if count > 1 else ''}, still", False)
            phase(f"{count} model{'s' if count > 1 else ''}, jogging", True)
        if elapsed:
            print(f"median identification wall time in the last phase {statistics.median(elapsed):.1f} ms")
        if tracking:
            _accuracy(args, console, sim, spin, phase_fn=(go_home, next_leg, jog), shown=shown,
                      sample=sample)
        go_home()
        return 0
    finally:
        if console is not None:
            console.shutdown()
        sim.stop()


def _accuracy(args, console, sim, spin, *, phase_fn, shown, sample) -> None:
    """Tracked centres against the sim's projected truth while the arm jogs."""
    import cv2
    import numpy as np

    from services.geometry import Pose
    from services.sim.render import project_point
    from services.sim.world import camera_pose, default_intrinsics

    go_home, next_leg, jog = phase_fn
    go_home()
    reader = _StreamReader(sim.camera_url)
    reader.start()
    jog["on"] = True
    next_leg()
    spin(1.0)
    shown.clear()
    sample[0] = True
    spin(args.seconds)
    sample[0] = False
    jog["on"] = False
    reader.stop.set()
    objects = {o["name"]: o for o in sim.truth()["objects"]}
    parts = [(_signature(cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR)), f)
             for j, f in list(reader.parts)]
    intr = default_intrinsics()
    errors, unmatched = [], 0
    sigs = np.stack([p[0] for p in parts]) if parts else None
    for sig, centres in shown:
        if sigs is None:
            break
        diff = np.abs(sigs - sig).mean(axis=(1, 2, 3))
        k = int(np.argmin(diff))
        if diff[k] > 2.0:   # no stream part has these pixels
            unmatched += 1
            continue
        t_cam = camera_pose(Pose(*parts[k][1]))
        for name, c in centres.items():
            o = objects.get(name.replace(" ", "_"))
            if o is None:
                continue
            truth = project_point(intr, t_cam, (o["x"], o["y"], o["z"] + o["height_mm"]))
            errors.append(float(np.hypot(c[0] - truth[0], c[1] - truth[1])))
    if errors:
        print(f"tracked centre vs projected truth, jogging at {args.jog_mm_s:g} mm/s: median "
              f"{np.median(errors):.2f} px, p95 {np.percentile(errors, 95):.2f} px over "
              f"{len(errors)} object-frames ({len(shown)} frames, {unmatched} not matched to "
              f"the stream); load average {os.getloadavg()[0]:.2f}")
    else:
        print("tracked centre vs projected truth: no tracked frame matched the stream")


if __name__ == "__main__":
    raise SystemExit(main())
