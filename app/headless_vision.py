"""Headless teaching and identification: ``gripsight teach`` and ``gripsight identify``.

``gripsight teach --image FILE --roi X,Y,W,H --name NAME [--library DIR]`` cuts the box
out of the image, checks it has enough keypoints and stores the model;
``gripsight identify --image FILE [--model NAME ...] [--library DIR] [--json]`` prints
every detection, the rejected ones with their reasons.

Exit codes: 0 done, 1 bad input (a one-line message on stderr, nothing saved), 2 a
usage error (argparse).
"""

from __future__ import annotations

import argparse
import json
import sys

from services import paths
from services.gripper.forces import default_force_n
from services.settings import load_settings
from services.vision.features import DETECTORS, DetectorError, DetectorSettings
from services.vision.models import (
    ModelLibrary,
    Thresholds,
    VisionInputError,
    read_image,
    teach,
)

__all__ = ["add_teach_arguments", "add_identify_arguments", "run_teach", "run_identify"]


def _roi(text: str) -> tuple[int, int, int, int]:
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"ROI must be X,Y,W,H integers, got {text!r}") from None
    if len(vals) != 4:
        raise argparse.ArgumentTypeError(f"ROI must be four integers X,Y,W,H, got {text!r}")
    return vals


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--image", required=True, help="image file (PNG, JPEG, ...)")
    parser.add_argument("--library", default=None, metavar="DIR",
                        help="model library folder (default: the user data directory's)")
    parser.add_argument("--detector", type=str.upper, choices=DETECTORS, default=None,
                        help="keypoint detector (default: settings vision.detector; for "
                             "identify, the one the models were taught with if they agree)")


def add_teach_arguments(parser: argparse.ArgumentParser) -> None:
    _common(parser)
    parser.add_argument("--roi", required=True, type=_roi, metavar="X,Y,W,H",
                        help="the object's box in image pixels")
    parser.add_argument("--name", required=True, help="the model's name")
    parser.add_argument("--replace", action="store_true",
                        help="re-teach: replace a model of the same name")
    parser.add_argument("--force-n", type=float, default=None, metavar="N",
                        help="grip force for this object (default: settings gripper.default_force_n)")
    parser.add_argument("--no-self-test", action="store_true",
                        help="skip the findability self-test (test views of the new model)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def add_identify_arguments(parser: argparse.ArgumentParser) -> None:
    _common(parser)
    parser.add_argument("--model", action="append", default=None, metavar="NAME",
                        help="identify only this model (repeatable; default: all)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def _context(args):
    settings, problems = load_settings()
    for p in problems:
        print(f"warning: {p}", file=sys.stderr)
    library = ModelLibrary(args.library if args.library else
                           paths.library_dir(settings.vision.library_dir))
    name = args.detector or settings.vision.detector
    params = {"hessian_threshold": settings.vision.hessian_threshold} if name == "SURF" else {}
    return settings, library, DetectorSettings.of(name, **params)


def _fail(command: str, exc: Exception) -> int:
    print(f"gripsight {command}: error: {exc}", file=sys.stderr)
    return 1


def run_teach(args) -> int:
    try:
        settings, library, detector = _context(args)
        image = read_image(args.image)
        force = default_force_n(settings.gripper) if args.force_n is None else args.force_n
        model = teach(image, args.roi, name=args.name, detector=detector,
                      thresholds=Thresholds.from_settings(settings.vision), grip_force_n=force)
        report = None
        if not args.no_self_test:
            from services.vision.findability import self_test

            report = self_test(model, image, args.roi, detector=detector)
        folder = library.add(model, replace=args.replace)
    except (VisionInputError, DetectorError, OSError) as exc:
        return _fail("teach", exc)
    x, y, w, h = model.roi
    if args.json:
        print(json.dumps({"model": model.name, "folder": str(folder), "roi": [x, y, w, h],
                          "detector": detector.name, "keypoints": model.n_keypoints,
                          "method": model.method,
                          "self_test": None if report is None else report.to_dict()},
                         indent=2))
        return 0
    how = "by features" if model.method == "features" else \
        "by its colour region and outline (too few keypoints for features)"
    print(f"taught {model.name!r}: {w}x{h} at {x},{y}, {model.n_keypoints} {detector.name} "
          f"keypoints, identified {how} -> {folder}")
    if report is not None:
        print(f"self-test: {report.summary()} ({report.elapsed_s:.1f} s)")
    return 0


def _text(det) -> str:
    head = "ACCEPTED" if det.accepted else f"rejected ({det.reason.value})"
    where = ""
    if det.centre is not None:
        where = f" centre ({det.centre[0]:.1f}, {det.centre[1]:.1f}) px"
        if det.angle_deg is not None:
            where += f", angle {det.angle_deg:.1f} deg"
    return f"{det.model_name} #{det.instance}: {head}{where}; {det.detail}"


def run_identify(args) -> int:
    from services.vision.identify import Identifier

    try:
        _settings, library, detector = _context(args)
        image = read_image(args.image)
        models, problems = library.load()
        for p in problems:
            print(f"warning: skipped model: {p}", file=sys.stderr)
        if args.model:
            have = {m.name for m in models}
            missing = [n for n in args.model if n not in have]
            if missing:
                raise VisionInputError(f"no model named {', '.join(map(repr, missing))} in "
                                       f"{library.root} (have: {sorted(have) or 'none'})")
            models = [m for m in models if m.name in set(args.model)]
        if not models:
            raise VisionInputError(f"no model to identify in {library.root}")
        taught = {m.detector for m in models}
        if args.detector is None and len(taught) == 1:
            detector = taught.pop()  # the detector the models were taught with
        result = Identifier(models, detector=detector).identify(image)
    except (VisionInputError, DetectorError, OSError, ValueError) as exc:
        return _fail("identify", exc)
    t = result.timings
    if args.json:
        print(json.dumps({"image": str(args.image), "detector": result.detector,
                          "keypoints": len(result.frame_features),
                          "timings_ms": {"detect": round(t.detect_ms, 2),
                                         "match": round(t.match_ms, 2),
                                         "homography": round(t.homography_ms, 2),
                                         "colour": round(t.colour_ms, 2)},
                          "detections": [d.to_dict() for d in result.detections]}, indent=2))
    else:
        print(f"{args.image}: {len(result.frame_features)} {result.detector} keypoints, "
              f"{len(result.accepted)} accepted, {len(result.rejected)} rejected, "
              f"{t.total_ms:.1f} ms")
        for d in result.detections:
            print("  " + _text(d))
    return 0
