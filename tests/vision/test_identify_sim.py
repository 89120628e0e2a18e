"""Acceptance of issue 3 on the simulated cell: the paper's yellow-versus-white clip.

The yellow clip is taught once from a rendered teaching scene (a box around its top
face), then identified in 50 seeded scenes where both clips and three distractors lie
at random positions and yaws (0-360 deg). With the colour check the yellow clip must
be accepted in >= 98 % of the scenes and the white clip never; with geometry alone
(SURF matching + homography, no back projection) the white clip is accepted too.

The same holds when the clip is taught from a loose box around it turned 20-45 deg
(the table in the box's corners): the colour score is relative to the model's own over
its teaching box, and the background around the box is taken out of the model.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from services.sim.render import Renderer, project_point
from services.sim.world import World, default_intrinsics, home_camera_pose
from services.vision.histogram import hs_histogram
from services.vision.identify import DEFAULT_DETECTOR, Identifier
from services.vision.models import teach
from services.vision.results import Rejection

N_SCENES = 50
FIRST_SEED = 1000
NEAR_PX = 10.0  # a detection belongs to a clip if its centre is this close to the truth


def _top_face_px(intr, t_base_cam, world, obj, local_xy) -> np.ndarray:
    """Pixels of points on an object's top face, given in its frame (mm)."""
    t = world.object_matrix(obj)
    pts = [t[:3, :3] @ np.array([x, y, obj.height_mm]) + t[:3, 3] for x, y in local_xy]
    return np.array([project_point(intr, t_base_cam, p) for p in pts])


def _image_angle_of_long_axis(intr, t_base_cam, world, obj) -> float:
    """Image direction (deg, from image x towards image y) of the object's y axis."""
    c, e = _top_face_px(intr, t_base_cam, world, obj, [(0.0, 0.0), (0.0, 10.0)])
    d = e - c
    return math.degrees(math.atan2(d[1], d[0])) % 360.0


@pytest.fixture(scope="module")
def cell():
    intr = default_intrinsics()
    return intr, home_camera_pose(), Renderer(intr, noise_sigma=2.0, rng=0)


@pytest.fixture(scope="module")
def taught(cell):
    """The operator's teaching: the yellow clip alone, square to the image, boxed."""
    intr, t_cam, renderer = cell
    world = World.random(0)
    for name in [o.name for o in world.objects if o.name != "yellow_clip"]:
        world.remove(name)
    world.place("yellow_clip", 420.0, 0.0, 0.0)
    clip = world.get("yellow_clip")
    hw, hl = clip.width_mm / 2, clip.length_mm / 2
    face = _top_face_px(intr, t_cam, world, clip, [(-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl)])
    x0, y0 = np.ceil(face.min(0) + 3).astype(int)     # 3 px inside the face's edges
    x1, y1 = np.floor(face.max(0) - 3).astype(int)
    image = renderer.render(world, t_cam)
    model = teach(image, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)), name="yellow_clip",
                  detector=DEFAULT_DETECTOR)
    return model, _image_angle_of_long_axis(intr, t_cam, world, clip)


def _near(det, xy) -> bool:
    return det.centre is not None and float(np.hypot(*(det.centre - xy))) < NEAR_PX


@pytest.mark.slow
def test_yellow_clip_accepted_white_clip_never(cell, taught):
    intr, t_cam, renderer = cell
    model, teach_angle = taught
    cv2.setNumThreads(1)
    with_colour = Identifier([model], detector=DEFAULT_DETECTOR)
    geometry_only = Identifier([model], detector=DEFAULT_DETECTOR, check_colour=False)
    counts = {k: 0 for k in ("yellow", "white", "other", "geo_yellow", "geo_white", "geo_other",
                             "white_wrong_colour")}
    angle_errors, missed = [], []
    for seed in range(FIRST_SEED, FIRST_SEED + N_SCENES):
        world = World.random(seed)
        frame = renderer.render(world, t_cam)
        truth = {}
        for name in ("yellow_clip", "white_clip"):
            obj = world.get(name)
            truth[name] = _top_face_px(intr, t_cam, world, obj, [(0.0, 0.0)])[0]
        for prefix, idf in (("", with_colour), ("geo_", geometry_only)):
            res = idf.identify(frame)
            found = {"yellow": False, "white": False}
            for d in res.accepted:
                if _near(d, truth["yellow_clip"]):
                    found["yellow"] = True
                    if not prefix:
                        want = (_image_angle_of_long_axis(intr, t_cam, world,
                                                          world.get("yellow_clip"))
                                - teach_angle) % 360.0
                        angle_errors.append(abs((d.angle_deg - want + 180.0) % 360.0 - 180.0))
                elif _near(d, truth["white_clip"]):
                    found["white"] = True
                else:
                    counts[prefix + "other"] += 1
            if not prefix:
                counts["white_wrong_colour"] += any(
                    d.reason is Rejection.WRONG_COLOUR and _near(d, truth["white_clip"])
                    for d in res.rejected)
            counts[prefix + "yellow"] += found["yellow"]
            counts[prefix + "white"] += found["white"]
            if not prefix and not found["yellow"]:
                missed.append((seed, [(d.reason, d.detail) for d in res.for_model("yellow_clip")]))
    report = (f"{N_SCENES} scenes, detector {DEFAULT_DETECTOR.name}: with colour check yellow "
              f"accepted {counts['yellow']}/{N_SCENES}, white accepted {counts['white']}/"
              f"{N_SCENES} (rejected for wrong colour in {counts['white_wrong_colour']}), other "
              f"accepted {counts['other']}; geometry only yellow "
              f"{counts['geo_yellow']}/{N_SCENES}, white {counts['geo_white']}/{N_SCENES}, "
              f"other {counts['geo_other']}; angle error median "
              f"{np.median(angle_errors):.2f} deg, max {np.max(angle_errors):.2f} deg; "
              f"missed {missed}")
    print("\n" + report)
    assert counts["yellow"] >= math.ceil(0.98 * N_SCENES), report
    assert counts["white"] == 0 and counts["other"] == 0, report
    # The paper's point: SURF alone confuses the clips (same print, different colour).
    assert counts["geo_white"] >= N_SCENES // 2, report
    assert np.median(angle_errors) < 2.0 and np.max(angle_errors) < 6.0, report


# -- loose teaching boxes (issue 3): a box the way an operator drags it ------------------

N_LOOSE = 24


def _teach_loose(cell, seed: int):
    """Teach the yellow clip, turned 20-45 deg, from a box 20-40 % larger than its
    top face's bounding box (so the table shows in the box's corners)."""
    intr, t_cam, renderer = cell
    rng = np.random.default_rng(seed)
    yaw = float(rng.uniform(20.0, 45.0) * rng.choice([-1.0, 1.0]))
    grow = float(rng.uniform(0.2, 0.4))
    world = World.random(0)
    for name in [o.name for o in world.objects if o.name != "yellow_clip"]:
        world.remove(name)
    world.place("yellow_clip", float(rng.uniform(430.0, 455.0)), float(rng.uniform(35.0, 95.0)),
                yaw)
    clip = world.get("yellow_clip")
    hw, hl = clip.width_mm / 2, clip.length_mm / 2
    face = _top_face_px(intr, t_cam, world, clip, [(-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl)])
    lo, hi = face.min(0), face.max(0)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * (1.0 + grow)
    x0, y0 = np.floor(centre - half).astype(int)
    x1, y1 = np.ceil(centre + half).astype(int)
    roi = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))
    model = teach(renderer.render(world, t_cam), roi, name="yellow_clip",
                  detector=DEFAULT_DETECTOR)
    return model, {"yaw": yaw, "grow": grow, "roi": roi}


@pytest.mark.slow
def test_loose_teaching_box_still_accepts_yellow_and_rejects_white(cell):
    """The colour score does not depend on how the box was drawn: taught from a loose
    box, the yellow clip is accepted and the white clip rejected in the same scenes.
    For contrast, the whole box's histogram (no background taken out, as a model of
    the first version) lets the white clip through: the table in the box's corners
    becomes part of the 'object colour' and the white clip's outline has it too."""
    intr, t_cam, renderer = cell
    cv2.setNumThreads(1)
    yellow, white, other, plain_white, rows = [], [], 0, 0, []
    for k in range(N_LOOSE):
        model, spec = _teach_loose(cell, 500 + k)
        # the first version's model: the whole box's H-S histogram and nothing else (no
        # background taken out, no light-stable colour: the paper's check alone)
        plain = dataclasses.replace(model, histogram=hs_histogram(model.crop),
                                    background_share=None, light_histogram=None,
                                    reference_bgr=None)
        world = World.random(2000 + k)
        frame = renderer.render(world, t_cam)
        truth = {n: _top_face_px(intr, t_cam, world, world.get(n), [(0.0, 0.0)])[0]
                 for n in ("yellow_clip", "white_clip")}
        res = Identifier([model], detector=DEFAULT_DETECTOR).identify(frame)
        scores = {n: [round(d.colour_score) for d in res.detections
                      if d.colour_score is not None and _near(d, truth[n])]
                  for n in truth}
        yellow.append(any(_near(d, truth["yellow_clip"]) for d in res.accepted))
        white.append(any(_near(d, truth["white_clip"]) for d in res.accepted))
        other += sum(not _near(d, truth["yellow_clip"]) and not _near(d, truth["white_clip"])
                     for d in res.accepted)
        res_plain = Identifier([plain], detector=DEFAULT_DETECTOR).identify(frame)
        plain_white += any(_near(d, truth["white_clip"]) for d in res_plain.accepted)
        rows.append((k, round(spec["yaw"]), round(100 * spec["grow"]),
                     round(100 * model.background_share), scores["yellow_clip"],
                     scores["white_clip"]))
    report = (f"{N_LOOSE} loose boxes: yellow accepted {sum(yellow)}/{N_LOOSE}, white accepted "
              f"{sum(white)}/{N_LOOSE}, other accepted {other}; whole-box histogram: white accepted {plain_white}/"
              f"{N_LOOSE}; (k, yaw deg, box +%, background %, yellow scores, white scores): "
              f"{rows}")
    print("\n" + report)
    assert all(yellow) and not any(white) and other == 0, report
    assert plain_white >= N_LOOSE // 2, report
