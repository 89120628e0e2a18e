"""Tracking between identifications: a track follows its object over sim frames, and
ends when the object is covered, leaves the image, or a re-detection disagrees."""

from __future__ import annotations

import urllib.request
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from services.geometry import Pose
from services.sim.render import Renderer, project_point
from services.sim.world import World, camera_pose, default_intrinsics, home_camera_pose
from services.vision.features import DetectorSettings
from services.vision.identify import Identifier
from services.vision.models import teach
from services.vision.tracking import TRACKED, VERIFIED, Tracker

SURF = DetectorSettings.of("SURF")
CLIP_XY = (450.0, 0.0)
CLIP_ROI = (392, 182, 156, 82)   # the clip's top face at CLIP_XY from the home pose


def _frame(image, seq, fps=25.0):
    return SimpleNamespace(image=image, seq=seq, timestamp=seq / fps)


def _result(frame, ident, model):
    return SimpleNamespace(frame=frame, identification=ident, models=(model,))


def _clip_only(seed=7):
    world = World.random(seed)
    for name in [o.name for o in world.objects if o.name != "yellow_clip"]:
        world.remove(name)
    world.place("yellow_clip", *CLIP_XY, 0.0)
    return world


@pytest.fixture(scope="module")
def taught():
    world = _clip_only()
    renderer = Renderer(default_intrinsics(), noise_sigma=2.0, rng=0)
    image = renderer.render(world, home_camera_pose())
    model = teach(image, CLIP_ROI, name="clip", detector=SURF)
    return world, renderer, model, Identifier([model], detector=SURF)


def _truth(world, t_cam):
    o = world.get("yellow_clip")
    return np.array(project_point(default_intrinsics(), t_cam, (o.x, o.y, o.height_mm)))


def _tracking(world, renderer, model, idf, **options):
    """A tracker with one track, started from an identification of the home frame."""
    tracker = Tracker(**options)
    f0 = _frame(renderer.render(world, home_camera_pose()), 0)
    tracker.verify(_result(f0, idf.identify(f0.image), model))
    assert len(tracker.step(f0).tracks) == 1
    return tracker, f0


def test_a_track_follows_the_moving_camera_between_late_identifications(taught):
    world, renderer, model, idf = taught
    tracker = Tracker()
    errors, pending, states = [], [], []
    for k in range(30):
        # the arm moves 2 mm a frame (50 mm/s at 25 fps); identification runs on every
        # third frame and its result arrives three frames later, as in the console
        t_cam = camera_pose(Pose(450 + 2.0 * k, 10 - 1.0 * k, 400, 180, 0, 0))
        frame = _frame(renderer.render(world, t_cam), k)
        if k % 3 == 0:
            pending.append((k + 3, _result(frame, idf.identify(frame.image), model)))
        for due, res in list(pending):
            if due == k:
                tracker.verify(res)
                pending.remove((due, res))
        state = tracker.step(frame)
        assert not state.ended, state.ended
        if k >= 3:
            (track,) = state.tracks
            assert track.seq == k and track.inliers >= tracker.min_inliers
            errors.append(float(np.hypot(*(track.centre - _truth(world, t_cam)))))
            states.append(track.state)
    assert np.median(errors) < 1.5, errors
    assert max(errors) < 3.0, errors
    assert set(states) == {VERIFIED}
    assert tracker.state(29).tracks[0].verified_seq == 24


def test_a_covered_object_ends_its_track(taught):
    world, renderer, model, idf = taught
    world = world.copy()
    tracker, f0 = _tracking(world, renderer, model, idf)
    box = next(o for o in World.random(7).objects if o.name == "blue_box")
    world.objects.append(box)
    world.place("blue_box", *CLIP_XY, 0.0)   # the taller box stands over the clip
    state = tracker.step(_frame(renderer.render(world, home_camera_pose()), 1))
    assert state.tracks == ()
    (end,) = state.ended
    assert end.model_name == "clip" and "few flow inliers" in end.reason


def test_a_disagreeing_or_missing_re_detection_ends_the_track(taught):
    world, renderer, model, idf = taught
    tracker, f0 = _tracking(world, renderer, model, idf, max_misses=2)
    ident = idf.identify(f0.image)
    # an identification that does not accept the model: first tracked, then ended
    empty = SimpleNamespace(detections=())
    for k, expect in ((1, TRACKED), (2, None)):
        f = _frame(f0.image, k)
        tracker.verify(_result(f, empty, model))
        state = tracker.step(f)
        if expect is None:
            assert state.tracks == () and "not re-detected in 2" in state.ended[0].reason
        else:
            assert state.tracks[0].state == expect
    # a re-detection about 30 px away from where the track had the clip on that frame
    tracker.verify(_result(f0, ident, model))
    old = tracker.step(_frame(f0.image, 3)).tracks[0]
    moved = world.copy()
    moved.place("yellow_clip", CLIP_XY[0] - 20.0, CLIP_XY[1], 0.0)
    elsewhere = idf.identify(renderer.render(moved, home_camera_pose()))
    assert elsewhere.accepted
    tracker.verify(_result(_frame(f0.image, 3), elsewhere, model))
    state = tracker.step(_frame(f0.image, 4))
    (end,) = state.ended
    assert end.track_id == old.track_id and "re-detection disagrees (" in end.reason
    assert all(t.track_id != old.track_id for t in state.tracks)


def test_a_track_that_leaves_the_image_ends(taught):
    world, renderer, model, idf = taught
    tracker, f0 = _tracking(world, renderer, model, idf)
    ends = []
    for k in range(1, 40):   # the arm moves away along base +y: the clip leaves at the right
        t_cam = camera_pose(Pose(450, 6.0 * k, 400, 180, 0, 0))
        ends += tracker.step(_frame(renderer.render(world, t_cam), k)).ended
        if ends:
            break
    (end,) = ends
    assert "left the image" in end.reason or "few flow inliers" in end.reason


def test_a_new_image_size_ends_the_tracks_instead_of_failing(taught):
    world, renderer, model, idf = taught
    tracker, f0 = _tracking(world, renderer, model, idf)
    small = _frame(np.ascontiguousarray(f0.image[::2, ::2]), 1)
    tracker.verify(_result(f0, idf.identify(f0.image), model))   # late, of the old size
    state = tracker.step(small)
    assert state.tracks == () and state.ended[0].reason == "the image size changed"
    assert tracker.step(_frame(small.image, 2)).tracks == ()


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="min_inliers must be >= 4"):
        Tracker(min_inliers=3)
    with pytest.raises(ValueError, match="agree_px must be a positive number"):
        Tracker(agree_px=float("nan"))


# --- the real simulator process ------------------------------------------------------

def _grab(sim) -> np.ndarray:
    with urllib.request.urlopen(sim.frame_url, timeout=5) as r:
        return cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)


def test_a_track_follows_an_object_the_sim_moves_and_drops_when_it_is_covered(sim_cell):
    sim = sim_cell
    for o in sim.truth()["objects"]:
        if o["name"] not in ("yellow_clip", "blue_box"):
            sim.control("remove", name=o["name"])
    sim.control("place", name="blue_box", x=900.0, y=-400.0)   # out of view, for later
    sim.control("place", name="yellow_clip", x=CLIP_XY[0], y=CLIP_XY[1], yaw_deg=0.0)
    f0 = _frame(_grab(sim), 0)
    model = teach(f0.image, CLIP_ROI, name="clip", detector=SURF)
    idf = Identifier([model], detector=SURF)
    tracker = Tracker()
    tracker.verify(_result(f0, idf.identify(f0.image), model))
    assert len(tracker.step(f0).tracks) == 1
    errors = []
    for k in range(1, 16):   # 1.5 mm a frame along base x (image v), no re-identification
        x = CLIP_XY[0] - 1.5 * k
        sim.control("place", name="yellow_clip", x=x, y=CLIP_XY[1], yaw_deg=0.0)
        truth = sim.truth()
        state = tracker.step(_frame(_grab(sim), k))
        assert not state.ended, state.ended
        (track,) = state.tracks
        clip = next(o for o in truth["objects"] if o["name"] == "yellow_clip")
        t_cam = camera_pose(Pose(*truth["flange"]))
        true_px = project_point(default_intrinsics(), t_cam,
                                (clip["x"], clip["y"], clip["height_mm"]))
        errors.append(float(np.hypot(*(track.centre - true_px))))
    assert np.median(errors) < 1.5, errors
    # the blue box (taller) put over the clip
    sim.control("place", name="blue_box", x=x, y=CLIP_XY[1], yaw_deg=0.0)
    state = tracker.step(_frame(_grab(sim), 16))
    assert state.tracks == ()
    assert "few flow inliers" in state.ended[0].reason
