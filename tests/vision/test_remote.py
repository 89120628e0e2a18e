"""Identification in a child process gives what the in-process Identifier gives."""

import numpy as np
import pytest

from services.geometry import Pose, pose_to_matrix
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
