"""Findability self-test at teaching: will the new model be found where the operator
will look for it?

The taught object is cut out of the teaching frame (its box, and for a texture-poor
model its outline, which may reach past the box) and the frame behind it is filled in
(``cv2.inpaint``, Telea's method), which gives the live background without the object.
The object is then laid back at its place turned, scaled, under other light and
blurred, as the operator's camera will see it: scales 0.6-1.5x (camera nearer and
farther), rotations all round, exposure 0.7 and 1.3, a white-balance shift of 8 %
(a webcam's auto white balance), and a defocus blur. Each test view is identified
with the model alone, as the console would, and the report says how often it was found
and, where it was not, which condition it fails under and what to do.

Qt-free; the teach dialog runs it off the GUI thread and ``gripsight teach`` prints it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from services.vision.features import DetectorSettings
from services.vision.models import Model

__all__ = ["SelfTestView", "FindabilityReport", "self_test", "TEST_SCALES", "self_test_views"]

#: Linear scales tested (1 = as taught), two rotations each at the teaching light.
TEST_SCALES = (0.6, 0.7, 0.85, 1.0, 1.25, 1.5)
_ROT_STEP = 97.0  # degrees between successive views' rotations: every quadrant is visited
#: Light and blur conditions, each tested at scale 1 (label, B G R gains, blur sigma px).
_CONDITIONS = (
    ("exposure 0.7", (0.7, 0.7, 0.7), 0.0),
    ("exposure 1.3", (1.3, 1.3, 1.3), 0.0),
    ("white balance warmer by 8 %", (0.92, 1.0, 1.08), 0.0),
    ("white balance cooler by 8 %", (1.08, 1.0, 0.92), 0.0),
    ("blur 1.5 px", (1.0, 1.0, 1.0), 1.5),
)
_HINTS = {
    "small": "move the camera closer or teach from nearer",
    "large": "move the camera farther away or teach from farther",
    "exposure": "teach under the light the cell works in, or fix the camera's exposure",
    "white balance": "fix the camera's white balance, or lower the model's min colour score",
    "blur": "keep the camera still and in focus while identifying, or teach a more "
            "textured side of the object",
    "rotation": "it is found only part of the time at that size: teach from nearer, or "
                "with the box around the whole object",
}


@dataclass(frozen=True)
class SelfTestView:
    """One test view and what identification made of it."""

    scale: float
    rotation_deg: float
    condition: str          # "teaching light" or one of the light / blur conditions
    found: bool
    reason: str             # why not, from the detection ("" when found)

    def to_dict(self) -> dict:
        return {"scale": self.scale, "rotation_deg": round(self.rotation_deg, 1),
                "condition": self.condition, "found": self.found, "reason": self.reason}


@dataclass(frozen=True)
class FindabilityReport:
    """The self-test's result.

    Attributes
    ----------
    views : tuple of SelfTestView
    elapsed_s : float
    method : str
        The model's identification method.
    """

    views: tuple[SelfTestView, ...] = field(repr=False)
    elapsed_s: float
    method: str

    @property
    def found(self) -> int:
        return sum(v.found for v in self.views)

    @property
    def total(self) -> int:
        return len(self.views)

    def failures(self) -> list[str]:
        """One sentence per condition the model fails under, with what to do."""
        out = []
        nominal = [v for v in self.views if v.condition == "teaching light"]
        bad = sorted({v.scale for v in nominal if not v.found})
        good = sorted({v.scale for v in nominal if v.found})
        if bad and good:
            small = [s for s in bad if s < min(good)]
            large = [s for s in bad if s > max(good)]
            if small:
                out.append(f"fails below {min(good):g}× scale: {_HINTS['small']}")
            if large:
                out.append(f"fails above {max(good):g}× scale: {_HINTS['large']}")
            inside = [v for v in nominal if not v.found and min(good) <= v.scale <= max(good)]
            if inside:
                turns = ", ".join(f"{v.rotation_deg:.0f}° at {v.scale:g}×" for v in inside)
                out.append(f"fails at some rotations ({turns}): {_HINTS['rotation']}")
        elif bad:
            out.append("not found at any scale or rotation at the teaching light: "
                       f"{nominal[0].reason if nominal else ''}")
        for v in self.views:
            if v.condition != "teaching light" and not v.found:
                key = next(k for k in ("exposure", "white balance", "blur")
                           if v.condition.startswith(k))
                out.append(f"fails under {v.condition}: {_HINTS[key]} ({v.reason})")
        return out

    def summary(self) -> str:
        """"found in 14 of 16 test views; fails below 0.7× scale: ..." """
        head = f"found in {self.found} of {self.total} test views"
        fails = self.failures()
        return head + ("" if not fails else "; " + "; ".join(fails))

    def to_dict(self) -> dict:
        return {"found": self.found, "total": self.total, "summary": self.summary(),
                "failures": self.failures(), "method": self.method,
                "elapsed_s": round(self.elapsed_s, 2),
                "views": [v.to_dict() for v in self.views]}


def self_test_views() -> list[tuple[float, float, str, tuple, float]]:
    """(scale, rotation deg, condition, gains, blur sigma) of every test view."""
    views, k = [], 0
    for s in TEST_SCALES:
        for _ in range(2):
            views.append((s, (23.0 + _ROT_STEP * k) % 360.0, "teaching light", (1.0,) * 3, 0.0))
            k += 1
    for label, gains, blur in _CONDITIONS:
        views.append((1.0, (23.0 + _ROT_STEP * k) % 360.0, label, gains, blur))
        k += 1
    return views


def _object_mask(model: Model, frame_shape, roi) -> np.ndarray:
    """(H, W) uint8 1 on the box and (shape models) the object's outline."""
    x, y, w, h = roi
    mask = np.zeros(frame_shape[:2], np.uint8)
    mask[y:y + h, x:x + w] = 1
    if model.outline_px is not None:
        pts = np.round((np.asarray(model.outline_px) + (x, y)) * 16).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1, cv2.LINE_8, shift=4)
    return mask


def self_test(model: Model, frame: np.ndarray, roi, *, detector: DetectorSettings,
              progress: Callable[[int, int], None] | None = None,
              cancelled: Callable[[], bool] | None = None, rng=0) -> FindabilityReport:
    """Identify ``model`` in test views made from its teaching frame.

    Parameters
    ----------
    model : Model
        The model just taught (not yet saved).
    frame : (H, W, 3) uint8
        The frame it was taught on (not modified).
    roi : (x, y, w, h)
        The teaching box.
    detector : DetectorSettings, keyword-only
        The detector identification will use.
    progress : callable(done, total), optional
        Called after each view.
    cancelled : callable() -> bool, optional
        Checked before each view; True stops the test (the report holds the views done).
    rng : int or numpy Generator
        Seeds the sensor noise added to each view.
    """
    from services.vision.identify import Identifier  # identify imports models

    t0 = time.perf_counter()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    x, y, w, h = (int(v) for v in roi)
    img = np.asarray(frame)
    obj = _object_mask(model, img.shape, (x, y, w, h))
    hole = cv2.dilate(obj, np.ones((7, 7), np.uint8))
    background = cv2.inpaint(img, hole, 5, cv2.INPAINT_TELEA)
    centre = np.array([x, y], float) + (model.centre_px if model.centre_px is not None
                                        else ((w - 1) / 2.0, (h - 1) / 2.0))
    idf = Identifier([model], detector=detector)
    views = self_test_views()
    out: list[SelfTestView] = []
    hh, ww = img.shape[:2]
    reach = 0.5 * max(TEST_SCALES) * math.hypot(w, h) + 32.0
    half = max(reach, 160.0), max(reach, 120.0)
    wx0, wy0 = max(0, int(centre[0] - half[0])), max(0, int(centre[1] - half[1]))
    wx1, wy1 = min(ww, int(centre[0] + half[0])), min(hh, int(centre[1] + half[1]))
    for i, (scale, rot, label, gains, blur) in enumerate(views):
        if cancelled is not None and cancelled():
            break
        m = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), -rot, scale)
        warped = cv2.warpAffine(img, m, (ww, hh), flags=cv2.INTER_LINEAR)
        wmask = cv2.warpAffine(obj, m, (ww, hh), flags=cv2.INTER_NEAREST)
        view = background.copy()
        np.copyto(view, warped, where=wmask[..., None].astype(bool))
        if gains != (1.0, 1.0, 1.0):
            view = cv2.transform(view, np.diag(np.asarray(gains, np.float32)))
        if blur > 0:
            view = cv2.GaussianBlur(view, (0, 0), blur)
        # identified in a window around the object (its largest size and 32 px on every
        # side, at least 320 x 240): the background near it, less work than the frame
        view = view[wy0:wy1, wx0:wx1]
        noise = rng.normal(0.0, 2.0, view.shape)
        view = np.clip(view + noise, 0, 255).astype(np.uint8)
        res = idf.identify(view)
        tol = max(10.0, 0.15 * scale * math.hypot(w, h))
        hit = [d for d in res.accepted if d.centre is not None
               and float(np.hypot(*(d.centre + (wx0, wy0) - centre))) <= tol]
        if hit:
            reason = ""
        else:
            dets = res.for_model(model.name)
            reason = dets[0].detail if dets else "no candidate"
            if dets and dets[0].reason is not None:
                reason = f"{dets[0].reason.value}: {reason}"
            elif dets:
                reason = "found elsewhere"
        out.append(SelfTestView(scale, rot, label, bool(hit), reason))
        if progress is not None:
            progress(i + 1, len(views))
    return FindabilityReport(tuple(out), time.perf_counter() - t0, model.method)
