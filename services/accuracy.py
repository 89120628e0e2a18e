"""The paper's 3-D accuracy experiment on the simulated cell (``gripsight accuracy``).

The paper puts the target at ten positions in front of the camera and compares the
coordinates from eqs. (2)-(4) with the true ones (all relative errors < 4 %). Here:

1. The camera and its mount are calibrated from simulated chessboard views
   (:func:`services.calibration.sim.sim_calibration`); the experiment uses only those estimates,
   never the simulator's true intrinsics or mount.
2. The yellow clip is taught from a render looking straight down at it (``--teach-depth``
   above it); each view's centre then comes from identification (SURF + back
   projection), as in the console, on up to three fresh frames per view. The model's
   minimum colour score is 120 (``--min-colour``, the settings' default): on the colour
   score's scale the taught box scores 200, the yellow clip 188-235 in these views and
   the white clip 0. When several candidates pass, the best colour match is taken.
3. Ten camera poses put the clip at depths 250-600 mm (camera z), at varied lateral
   offsets, tilts and rolls. The robot moves the camera D along its own x axis,
   commanded with the calibrated mount, and both views are rendered from where the
   robot really put the camera.
4. Three runs: the paper's method on an exact move (the target), the general method
   on an imperfect move (D + 0.8 mm, 0.3 deg about a random axis; the robot reports
   the pose it reached; the target), and for contrast the paper's method on that same
   imperfect move (no target).

Relative error: ``|error| / |true|`` for an axis whose true values keep one sign and
stay away from zero (at least a tenth of the distance to the camera); for axes that
cross or approach zero it is ``|error| / distance to the camera`` (the output says
which). The truth for a view pair is the physical point the model's centre denotes:
the teach crop's centre pixel back-projected onto the clip's top face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.geometry import invert, rot_z, translation
from services.progress import Progress
from services.vision.stereo import (
    DegenerateGeometry,
    StereoPosition,
    baseline_move,
    camera_pose,
    locate_binocular,
    triangulate,
)

__all__ = ["MAX_RELATIVE_ERROR", "MAX_MEAN_ABS_MM", "TEACH_DEPTH_MM", "run_experiment",
           "format_report", "position_errors"]

MAX_RELATIVE_ERROR = 0.01      # per axis, every position (the paper reports < 4 %)
MAX_MEAN_ABS_MM = 2.0          # mean absolute 3-D error
TEACH_DEPTH_MM = 470.0  # measured: fewer misses at 560-600 mm than teaching at 300 or 400
FRAMES_PER_VIEW = 3
AXES = ("X", "Y", "Z")
RUNS = (  # name, method, imperfect move, has a target
    ("paper", "binocular", False, True),
    ("general", "triangulation", True, True),
    ("paper_on_imperfect_move", "binocular", True, False),
)


# ------------------------------------------------------------------------ scene set-up

def _rotation(axis, deg: float) -> np.ndarray:
    t = np.eye(4)
    a = np.asarray(axis, dtype=float)
    t[:3, :3] = cv2.Rodrigues(a / np.linalg.norm(a) * math.radians(deg))[0]
    return t


def _camera_looking_at(p_target, offset_cam, *, tilt_deg, azimuth_deg, roll_deg) -> np.ndarray:
    """``T_base_cam`` that sees ``p_target`` at camera coordinates ``offset_cam``."""
    tilt, az = math.radians(tilt_deg), math.radians(azimuth_deg)
    z = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)])
    x = np.cross(z, (0.0, 0.0, 1.0))
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([0.0, 1.0, 0.0])
    r = np.c_[x, np.cross(z, x), z] @ rot_z(roll_deg)[:3, :3]
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = np.asarray(p_target, float) - r @ np.asarray(offset_cam, float)
    return t


def _top_face_point(pixel, intrinsics, t_base_cam, top_z: float) -> np.ndarray:
    """Back-project an observed pixel onto the plane z = top_z (base frame)."""
    n = cv2.undistortPoints(np.array(pixel, np.float64).reshape(1, 1, 2), intrinsics.matrix,
                            intrinsics.dist_coeffs,
                            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100,
                                      1e-12)).reshape(2)
    d = t_base_cam[:3, :3] @ np.array([n[0], n[1], 1.0])
    o = t_base_cam[:3, 3]
    return o + (top_z - o[2]) / d[2] * d


@dataclass(frozen=True)
class _Cell:
    """The simulated cell as the experiment drives it."""

    world: object
    renderer: object
    true_intrinsics: object

    def true_camera(self, t_base_flange: np.ndarray) -> np.ndarray:
        """Where the simulated camera really is (its physics; ground truth only)."""
        from services.sim.world import camera_pose as sim_camera_pose

        return sim_camera_pose(t_base_flange)

    def shoot(self, t_base_flange: np.ndarray) -> np.ndarray:
        return self.renderer.render(self.world, self.true_camera(t_base_flange))


class _Centres:
    """The clip's centre in a view: identification (the tool) or the true projection."""

    def __init__(self, cell: _Cell, mount_cal: np.ndarray, *, source: str, noise_px: float,
                 min_colour_score: float, teach_depth_mm: float,
                 rng: np.random.Generator, refine: bool = True) -> None:
        self.cell, self.source, self.noise_px, self.rng = cell, source, noise_px, rng
        self.refine = refine
        self.refined = self.unrefined = 0
        clip = cell.world.get("yellow_clip")
        self.top_z = float(clip.z + clip.height_mm)
        top = clip.table_matrix() @ np.array([0.0, 0.0, clip.height_mm, 1.0])
        # Teach view: the camera straight above the clip, aimed with the calibrated
        # mount; the operator's box is the clip's outline in that view.
        t_cam = _camera_looking_at(top[:3], (0, 0, teach_depth_mm), tilt_deg=0,
                                   azimuth_deg=0, roll_deg=0)
        t_flange = t_cam @ invert(mount_cal)
        image = cell.shoot(t_flange)
        t_true = cell.true_camera(t_flange)
        corners = clip.box_corners() @ clip.table_matrix()[:3, :3].T + clip.table_matrix()[:3, 3]
        uv, _ = cv2.projectPoints(
            corners @ invert(t_true)[:3, :3].T + invert(t_true)[:3, 3], np.zeros(3),
            np.zeros(3), cell.true_intrinsics.matrix, cell.true_intrinsics.dist_coeffs)
        uv = uv.reshape(-1, 2)
        x0, y0 = np.floor(uv.min(0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(0)).astype(int) + 2
        self.roi = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))
        centre_px = (x0 + (x1 - x0 - 1) / 2.0, y0 + (y1 - y0 - 1) / 2.0)
        self.truth_base = _top_face_point(centre_px, cell.true_intrinsics, t_true, self.top_z)
        self.identifier = None
        if source == "identify":
            from services.vision.features import DetectorSettings
            from services.vision.identify import Identifier
            from services.vision.models import Thresholds, teach

            detector = DetectorSettings.of("SURF")
            model = teach(image, self.roi, name="yellow_clip", detector=detector,
                          thresholds=Thresholds(min_colour_score=min_colour_score))
            self.identifier = Identifier([model], detector=detector)
            self.model = model

    def true_pixel(self, t_base_flange: np.ndarray) -> np.ndarray:
        """Where the truth point projects in the view (simulation only), px."""
        t = invert(self.cell.true_camera(t_base_flange))
        pc = t[:3, :3] @ self.truth_base + t[:3, 3]
        uv, _ = cv2.projectPoints(pc.reshape(1, 1, 3), np.zeros(3), np.zeros(3),
                                  self.cell.true_intrinsics.matrix,
                                  self.cell.true_intrinsics.dist_coeffs)
        return uv.reshape(2)

    def centre(self, t_base_flange: np.ndarray):
        """(2,) px, or None when the clip is not identified in any of the frames."""
        if self.source == "truth":
            return self.true_pixel(t_base_flange) + self.rng.normal(0.0, self.noise_px, 2)
        # As an operator would: a fresh frame when the first is not identified.
        for _ in range(FRAMES_PER_VIEW):
            frame = self.cell.shoot(t_base_flange)
            found = [d for d in self.identifier.identify(frame).detections
                     if d.reason is None and d.model_name == "yellow_clip"]
            if found:
                # Several candidates can pass (the white clip shares the print): the
                # best colour match is the yellow clip.
                best = max(found, key=lambda d: d.colour_score)
                if self.refine:
                    from services.vision.refine import refine_detection

                    res = refine_detection(frame, self.model.crop, best,
                                           centre_px=self.model.centre_px)
                    self.refined += res.refined
                    self.unrefined += not res.refined
                    best = res.detection
                return np.asarray(best.centre, dtype=float)
        return None


# -------------------------------------------------------------------------- the runs

def _plan(n: int, depths, baseline_mm: float, intrinsics, rng: np.random.Generator):
    """Camera-1 coordinates of the target and view directions for ``n`` positions.

    Lateral offsets are drawn as large as keeps the whole clip (a 36 mm radius) inside
    both views with a 20 px margin, and at most 12 % of the depth.
    """
    out = []
    fx, fy = intrinsics.fx, intrinsics.fy
    half_w = min(intrinsics.cx, intrinsics.width - intrinsics.cx) - 20.0
    half_h = min(intrinsics.cy, intrinsics.height - intrinsics.cy) - 20.0
    for z in np.linspace(depths[0], depths[1], n):
        a_max = max(0.0, min(0.12 * z, half_w * z / fx - abs(baseline_mm) / 2 - 36.0))
        y_max = max(0.0, min(0.12 * z, half_h * z / fy - 36.0))
        a = rng.uniform(-a_max, a_max)          # X from the middle of the baseline
        y = rng.uniform(-y_max, y_max)
        out.append({"offset_cam": (a + baseline_mm / 2, y, float(z)),
                    "tilt_deg": rng.uniform(0.0, 25.0), "azimuth_deg": rng.uniform(0, 360),
                    "roll_deg": rng.uniform(-180.0, 180.0),
                    "error_axis": rng.normal(size=3)})
    return out


def _relative(errors: np.ndarray, truth: np.ndarray, distance: np.ndarray):
    """Per-axis relative errors and, per axis, the denominator used."""
    rel, used = np.empty_like(errors), []
    for k in range(3):
        t = truth[:, k]
        keeps_sign = np.all(t > 0) or np.all(t < 0)
        if keeps_sign and np.all(np.abs(t) >= 0.1 * distance):
            rel[:, k], name = np.abs(errors[:, k]) / np.abs(t), "|true|"
        else:
            rel[:, k], name = np.abs(errors[:, k]) / distance, "distance to camera"
        used.append(name)
    return rel, used


def run_experiment(*, seed: int = 1, baseline_mm: float = 40.0, positions: int = 10,
                   depths=(250.0, 600.0), move_error_mm: float = 0.8,
                   move_error_deg: float = 0.3, centres: str = "identify",
                   centre_noise_px: float = 0.2, min_colour_score: float = 120.0,
                   teach_depth_mm: float = TEACH_DEPTH_MM, calibration_views: int = 20,
                   refine: bool = True, progress=None) -> dict:
    """Run the experiment; returns the JSON-ready report (see the module notes).
    ``progress``: a :class:`services.progress.Progress` over the positions."""
    from services.calibration.sim import sim_calibration
    from services.sim.render import Renderer
    from services.sim.world import World, default_intrinsics

    progress = progress or Progress(None, enabled=False)
    progress.step("calibrating")
    calib = sim_calibration(seed=seed, n_views=calibration_views)
    intr, mount_cal = calib.camera.intrinsics, np.asarray(calib.hand_eye.T_flange_cam)
    world = World.random(seed)
    truth_intr = default_intrinsics()
    cell = _Cell(world, Renderer(truth_intr, rng=np.random.default_rng(seed + 7)),
                 truth_intr)
    rng = np.random.default_rng(seed + 99)
    finder = _Centres(cell, mount_cal, source=centres, noise_px=centre_noise_px,
                      min_colour_score=min_colour_score, teach_depth_mm=teach_depth_mm,
                      rng=rng, refine=refine)
    p_true_base = finder.truth_base

    rows = {name: [] for name, *_ in RUNS}
    for k, spec in enumerate(_plan(positions, depths, baseline_mm, intr, rng)):
        progress.start_item()
        progress.step("identifying in both views")
        t_cam1 = _camera_looking_at(p_true_base, spec["offset_cam"], tilt_deg=spec["tilt_deg"],
                                    azimuth_deg=spec["azimuth_deg"], roll_deg=spec["roll_deg"])
        flange1 = t_cam1 @ invert(mount_cal)           # commanded with the calibrated mount
        exact2 = baseline_move(flange1, mount_cal, baseline_mm=baseline_mm)
        imperfect2 = (flange1 @ mount_cal @ translation(baseline_mm + move_error_mm, 0, 0)
                      @ _rotation(spec["error_axis"], move_error_deg) @ invert(mount_cal))
        c1 = finder.centre(flange1)
        t_true1 = cell.true_camera(flange1)
        truth_cam = invert(t_true1)[:3, :3] @ p_true_base + invert(t_true1)[:3, 3]
        view2 = {}
        for flange2 in (exact2, imperfect2):
            view2[id(flange2)] = finder.centre(flange2)
        for name, method, imperfect, _ in RUNS:
            flange2 = imperfect2 if imperfect else exact2
            c2 = view2[id(flange2)]
            t_cal1 = camera_pose(flange1, mount_cal)
            row = {"position": k + 1, "truth_camera_mm": truth_cam.tolist(),
                   "truth_base_mm": p_true_base.tolist(),
                   "centre1_px": None if c1 is None else list(map(float, c1)),
                   "centre2_px": None if c2 is None else list(map(float, c2)),
                   "centre_error_px": [
                       None if c is None else float(np.linalg.norm(c - finder.true_pixel(f)))
                       for c, f in ((c1, flange1), (c2, flange2))]}
            try:
                if method == "binocular":
                    res: StereoPosition = locate_binocular(
                        c1, c2, intrinsics=intr, baseline_mm=baseline_mm, T_base_cam1=t_cal1)
                else:
                    res = triangulate(c1, c2, intrinsics=intr, T_base_cam1=t_cal1,
                                      T_base_cam2=camera_pose(flange2, mount_cal))
            except DegenerateGeometry as exc:
                row["error"] = str(exc)
                rows[name].append(row)
                continue
            row.update({"camera_mm": list(res.camera_mm), "base_mm": list(res.base_mm),
                        "sigma_camera_mm": list(res.sigma_camera_mm),
                        "disparity_px": res.disparity_px, "ray_gap_mm": res.ray_gap_mm,
                        "baseline_mm": res.baseline_mm})
            rows[name].append(row)
        progress.finish_item(ok=all("error" not in r[-1] for r in rows.values()))
    return {
        "calibration": calib.summary(), "baseline_mm": baseline_mm, "seed": seed,
        "depths_mm": list(depths), "centres": centres, "ecc_refine": bool(refine and centres == "identify"),
        "ecc_refined_views": [finder.refined, finder.unrefined],
        "min_colour_score": min_colour_score if centres == "identify" else None,
        "teach_depth_mm": teach_depth_mm if centres == "identify" else None,
        "centre_noise_px": centre_noise_px if centres == "truth" else None,
        "imperfect_move": {"extra_mm_along_camera_x": move_error_mm,
                           "rotation_deg": move_error_deg, "rotation_axis": "random per position"},
        "targets": {"max_relative_error": MAX_RELATIVE_ERROR, "mean_abs_3d_mm": MAX_MEAN_ABS_MM},
        "runs": [_summarise(name, method, imperfect, target, rows[name])
                 for name, method, imperfect, target in RUNS],
    }


def _summarise(name, method, imperfect, has_target, rows) -> dict:
    ok = [r for r in rows if "error" not in r]
    out = {"name": name, "method": method,
           "move": "imperfect (reached pose used)" if method == "triangulation" and imperfect
           else ("imperfect (nominal D assumed)" if imperfect else "exact D along camera x"),
           "has_target": has_target, "positions": rows, "failed": len(rows) - len(ok)}
    if not ok:
        out["met"] = False
        return out
    for frame in ("camera", "base"):
        truth = np.array([r[f"truth_{frame}_mm"] for r in ok])
        got = np.array([r[f"{frame}_mm"] for r in ok])
        dist = np.linalg.norm(np.array([r["truth_camera_mm"] for r in ok]), axis=1)
        err = got - truth
        rel, used = _relative(err, truth, dist)
        for r, e, q in zip(ok, err, rel, strict=True):
            r[f"error_{frame}_mm"] = e.tolist()
            r[f"relative_error_{frame}"] = q.tolist()
        out[frame] = {"max_relative_error": dict(zip(AXES, rel.max(0).tolist(), strict=True)),
                      "normalised_by": dict(zip(AXES, used, strict=True)),
                      "mean_abs_3d_mm": float(np.linalg.norm(err, axis=1).mean()),
                      "max_abs_3d_mm": float(np.linalg.norm(err, axis=1).max())}
    out["met"] = bool(out["failed"] == 0 and all(
        max(out[f]["max_relative_error"].values()) < MAX_RELATIVE_ERROR
        and out[f]["mean_abs_3d_mm"] < MAX_MEAN_ABS_MM for f in ("camera", "base")))
    return out


# ----------------------------------------------------------------------------- output

def format_report(rep: dict) -> str:
    cal = rep["calibration"]
    lines = [
        f"calibration (simulated chessboard views): RMS {cal['camera']['rms_px']:.3f} px, "
        f"fx error {cal['vs_simulator_truth']['fx_error_pct']:+.3f} %, mount error "
        f"{cal['vs_simulator_truth']['mount_translation_error_mm']:.2f} mm / "
        f"{cal['vs_simulator_truth']['mount_rotation_error_deg']:.3f} deg",
        f"baseline D = {rep['baseline_mm']:.1f} mm; centres from "
        + ("identification (SURF + back projection)" if rep["centres"] == "identify"
           else f"the true projection + {rep['centre_noise_px']} px noise"),
        "relative error = |error| / |true|, or |error| / distance to the camera for axes "
        "marked *; targets: every relative error < "
        f"{100 * rep['targets']['max_relative_error']:.0f} %, mean |3-D error| < "
        f"{rep['targets']['mean_abs_3d_mm']:.0f} mm",
    ]
    for run in rep["runs"]:
        lines += ["", f"== {run['name']}: {run['method']}, move {run['move']}"
                  + ("" if run["has_target"] else " (for contrast, no target)")]
        for frame in ("camera", "base"):
            if frame not in run:
                continue
            star = {a: "*" if run[frame]["normalised_by"][a] != "|true|" else " " for a in AXES}
            lines.append(f"  {frame} frame   " + "".join(
                f"{'true ' + a:>9} {'got ' + a:>9} {'rel' + star[a]:>7}  " for a in AXES)
                + f"{'|err| mm':>9}")
            for r in run["positions"]:
                if "error" in r:
                    lines.append(f"  {r['position']:>2}  no position: {r['error']}")
                    continue
                t, g, q = r[f"truth_{frame}_mm"], r[f"{frame}_mm"], r[f"relative_error_{frame}"]
                lines.append(f"  {r['position']:>2}           " + "".join(
                    f"{t[i]:9.2f} {g[i]:9.2f} {100 * q[i]:6.2f}%  " for i in range(3))
                    + f"{np.linalg.norm(r[f'error_{frame}_mm']):9.2f}")
            s = run[frame]
            lines.append("  max relative error: " + ", ".join(
                f"{a} {100 * v:.2f} %" for a, v in s["max_relative_error"].items())
                + f";  mean |3-D error| {s['mean_abs_3d_mm']:.2f} mm "
                f"(max {s['max_abs_3d_mm']:.2f})")
        if run["has_target"]:
            lines.append(f"  targets {'MET' if run['met'] else 'NOT MET'}")
    return "\n".join(lines)


def position_errors(run: dict, frame: str = "camera") -> dict[str, np.ndarray]:
    """Per located position of one run of the report: ``depth_mm`` (the true camera z),
    ``abs_3d_mm`` (|3-D error|) and ``max_relative`` (the largest axis' relative error),
    sorted by depth; positions without a result are left out."""
    rows = sorted((r for r in run["positions"] if f"error_{frame}_mm" in r),
                  key=lambda r: r["truth_camera_mm"][2])
    return {"depth_mm": np.array([r["truth_camera_mm"][2] for r in rows], dtype=float),
            "abs_3d_mm": np.array([np.linalg.norm(r[f"error_{frame}_mm"]) for r in rows],
                                  dtype=float),
            "max_relative": np.array([max(r[f"relative_error_{frame}"]) for r in rows],
                                     dtype=float)}
