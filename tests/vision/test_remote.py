"""Identification in a child process gives what the in-process Identifier gives."""

import os

import numpy as np
import pytest

from services import thread_policy
from services.geometry import Pose, pose_to_matrix
from services.thread_policy import POLICIES
from services.vision.features import DetectorSettings
from services.vision.identify import Identifier
from services.vision.models import teach
from services.vision.remote import RemoteIdentifier, VisionProcessError


@pytest.fixture(scope="module")
def scene():
    from services.sim.render import Renderer
    from services.sim.world import DEFAULT_MOUNT, World, default_intrinsics

    world = World.random(3)
    img = Renderer(default_intrinsics(), rng=np.random.default_rng(1)).render(
        world, pose_to_matrix(Pose(450, 0, 400, 180, 0, 0)) @ DEFAULT_MOUNT)
    det = DetectorSettings.of("SIFT")
    model = teach(img, (150, 250, 120, 200), name="patch", detector=det)
    return img, model, det


def test_remote_results_equal_in_process_results(scene):
    img, model, det = scene
    local = Identifier([model], detector=det).identify(img, back_projections=True)
    with RemoteIdentifier(det) as remote:
        remote.set_models([model])
        got = remote.identify(img, back_projections=True)
        assert remote.pid is not None
    assert [d.to_dict()["accepted"] for d in got.detections] == \
        [d.to_dict()["accepted"] for d in local.detections]
    assert len(got.frame_features) == len(local.frame_features)
    a, b = got.detections[0], local.detections[0]
    assert np.allclose(a.centre, b.centre, atol=1e-6) and a.inliers == b.inliers
    assert set(got.back_projections) == {"patch"}
    assert np.array_equal(got.back_projections["patch"], local.back_projections["patch"])


def test_errors_in_the_child_are_typed_and_it_carries_on(scene):
    img, model, det = scene
    with RemoteIdentifier(det) as remote:
        with pytest.raises(VisionProcessError, match="uint8|image"):
            remote.identify(np.zeros((10, 10), np.float64))
        assert len(remote.identify(img).frame_features) > 0


def test_a_killed_child_is_reported_then_restarted(scene):
    img, model, det = scene
    with RemoteIdentifier(det) as remote:
        remote.set_models([model])
        remote._proc.kill()
        remote._proc.wait()
        with pytest.raises(VisionProcessError, match="ended"):
            remote.identify(img)
        res = remote.identify(img)   # a new child, with the models again
        assert res.for_model("patch")


def test_close_ends_the_child(scene):
    remote = RemoteIdentifier(scene[2])
    proc = remote._proc
    remote.close()
    assert proc.poll() is not None


def test_the_thread_policy_is_in_force_inside_the_vision_process(scene, monkeypatch):
    # A parent asking for more threads does not change what the vision process runs with.
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    with RemoteIdentifier(scene[2]) as remote:
        state = remote.thread_state()   # measured by the child itself
        assert state["pid"] == remote.pid != os.getpid()
        blas = [p for p in state["blas"] if p["user_api"] == "blas"]
        assert blas, state   # numpy's OpenBLAS at least
        assert all(p["threads"] == POLICIES["vision"].blas for p in blas), state
        assert state["opencv"] == POLICIES["vision"].opencv
        thread_policy.check("vision", state)


def test_a_policy_not_in_force_is_named():
    state = {"pid": 1, "opencv": 4,
             "blas": [{"library": "libopenblas.so", "api": "openblas", "user_api": "blas",
                       "threads": 2}]}
    with pytest.raises(thread_policy.ThreadPolicyError, match="libopenblas.so has 2.*OpenCV has 4"):
        thread_policy.check("vision", state)
    with pytest.raises(thread_policy.ThreadPolicyError, match="no thread policy for role 'gpu'"):
        thread_policy.child_env("gpu")
    assert thread_policy.child_env("vision", {})["OPENBLAS_NUM_THREADS"] == "1"
