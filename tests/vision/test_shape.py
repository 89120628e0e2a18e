"""The object's short side from its silhouette in the teaching box (services.vision.shape)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.sim.render import Renderer, project_point
from services.sim.world import World, default_intrinsics, home_camera_pose
from services.vision.histogram import colour_model
from services.vision.shape import object_axis


def _axis_err(a: float, b: float) -> float:
    return abs((a - b + 90.0) % 180.0 - 90.0)


def _scene(angle_deg: float, *, size=(40, 90), seed=0):
    """A yellow card with dark print turned by ``angle_deg`` on a noisy beige table;
    returns the image and a loose axis-aligned box around the card."""
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal((170, 190, 200), 6, (300, 300, 3)), 0, 255).astype(np.uint8)
    rect = ((150.0, 150.0), (float(size[0]), float(size[1])), float(angle_deg))
    pts = cv2.boxPoints(rect).astype(np.int32)
    cv2.fillConvexPoly(img, pts, (30, 200, 220))
    a = math.radians(angle_deg)
    for _ in range(12):  # print: dark marks inside the card (offsets in the card's frame)
        u, v = rng.uniform(-12, 12), rng.uniform(-30, 30)
        c = (150 + u * math.cos(a) - v * math.sin(a), 150 + u * math.sin(a) + v * math.cos(a))
        cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(2, 6)), (40, 40, 40), -1)
    x0, y0 = pts.min(0)
    x1, y1 = pts.max(0)
    g = 12
    return img, (int(x0) - g, int(y0) - g, int(x1 - x0) + 2 * g, int(y1 - y0) + 2 * g)


@pytest.mark.parametrize("angle", [0, 17, 35, 60, 90, 125, 160])
def test_short_side_of_a_turned_card_in_a_loose_box(angle):
    img, (x, y, w, h) = _scene(angle)
    cm = colour_model(img, (x, y, w, h))
    ax = object_axis(img[y:y + h, x:x + w], cm.ring_histogram)
    assert ax is not None
    # cv2's rectangle angle turns its width side (40 px, the short one) from the x axis
    assert _axis_err(ax.short_axis_deg, angle % 180) < 1.5, (ax, angle)
    assert ax.elongation == pytest.approx(90 / 40, rel=0.1)


def test_no_answer_without_a_ring_a_square_object_or_an_empty_box():
    img, (x, y, w, h) = _scene(30)
    crop = img[y:y + h, x:x + w]
    assert object_axis(crop, None) is None
    sq, (x, y, w, h) = _scene(30, size=(60, 60))
    assert object_axis(sq[y:y + h, x:x + w], colour_model(sq, (x, y, w, h)).ring_histogram) is None
    table = img[:60, :60]  # only table: nothing differs from the ring
    assert object_axis(table, colour_model(img, (0, 0, 60, 60)).ring_histogram) is None
    assert object_axis(np.zeros((5, 5, 3), np.uint8), np.ones((16, 16))) is None
    assert object_axis(crop, np.zeros((16, 16))) is None
    assert object_axis(crop, np.full((16, 16), np.nan)) is None


@pytest.mark.parametrize("jpeg", [False, True], ids=["render", "jpeg85"])
@pytest.mark.parametrize("name", ["yellow_clip", "white_clip"])
def test_clips_rendered_by_the_simulator(name, jpeg):
    # loose boxes (10-35 % larger than the clip's image) around clips turned -60..60 deg;
    # jpeg85: as the console receives them from the simulated camera's stream (quality
    # 85), whose fringes and blocks once turned the silhouette's rectangle by up to 3 deg
    K, T = default_intrinsics(), home_camera_pose()
    errs = []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        w = World.random(7, n_distractors=0)
        w.objects = [o for o in w.objects if o.name == name]
        w.place(name, 470.0 + rng.uniform(-20, 20), 50.0 + rng.uniform(-20, 20),
                float(rng.uniform(-60, 60)))
        img = Renderer(K, rng=np.random.default_rng(seed)).render(w, T)
        if jpeg:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        o = w.objects[0]
        tm = o.table_matrix()
        top = np.array([project_point(K, T, (tm @ np.r_[p, 1.0])[:3])
                        for p in o.box_corners()[4:]])
        (x0, y0), (x1, y1) = top.min(0), top.max(0)
        grow = 1.0 + rng.uniform(0.1, 0.35)
        bw, bh = (x1 - x0) * grow, (y1 - y0) * grow
        roi = (int((x0 + x1 - bw) / 2), int((y0 + y1 - bh) / 2), int(bw), int(bh))
        x, y, bw, bh = roi
        ax = object_axis(img[y:y + bh, x:x + bw], colour_model(img, roi).ring_histogram)
        assert ax is not None, seed
        # truth: the clip's x axis (its width, the short side) seen in the image
        c = np.array(project_point(K, T, (o.x, o.y, o.height_mm)))
        a = math.radians(o.yaw_deg)
        d = np.array(project_point(K, T, (o.x + 10 * math.cos(a), o.y + 10 * math.sin(a),
                                          o.height_mm))) - c
        errs.append(_axis_err(ax.short_axis_deg, math.degrees(math.atan2(d[1], d[0])) % 180))
    print(f"\n{name} ({'jpeg 85' if jpeg else 'render'}): short side error over "
          f"{len(errs)} loose boxes, max {max(errs):.2f} deg")
    assert max(errs) < 1.0


def test_a_box_drawn_inside_the_object_gives_no_axis():
    # the ring then holds the object's own colour, and what is left is its print: the
    # caller must fall back on the box rather than take the print's shape for the object
    img, _ = _scene(30, size=(80, 160))
    for roi in ((120, 120, 60, 60), (130, 110, 40, 80)):
        x, y, w, h = roi
        assert object_axis(img[y:y + h, x:x + w], colour_model(img, roi).ring_histogram) is None
