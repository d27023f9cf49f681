"""Pose features: rest is zero, each kind is what it says, against scipy."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artprt.exporter import load_character
from artprt.runtime.features import FEATURE_KINDS, PoseFeatures, euler_xyz
from artprt.samples.sample_character import SAMPLE_PATH


@pytest.fixture(scope="module")
def sample():
    return load_character(SAMPLE_PATH)


@pytest.mark.parametrize("kind", FEATURE_KINDS)
def test_the_rest_pose_has_zero_features_and_the_root_is_left_out(sample, kind):
    features = PoseFeatures(sample.skeleton, kind)
    assert sample.skeleton.root_joint not in features.joints
    assert len(features.joints) == len(sample.skeleton.joints) - 1
    assert features.count == {"quaternion": 3, "matrix": 9, "euler": 3}[kind] * len(features.joints)
    np.testing.assert_allclose(features.compute(sample.skeleton.rest_pose()), 0, atol=1e-12)


def test_each_kind_is_the_rotation_relative_to_rest(sample):
    pose = sample.clip("wave").sample(0.7)
    joints = PoseFeatures(sample.skeleton).joints
    relative = (Rotation.from_quat(sample.skeleton.rest.rotation[joints]).inv()
                * Rotation.from_quat(pose.rotation[joints]))
    quats = relative.as_quat()
    quats *= np.where(quats[:, 3:] < 0, -1, 1)
    np.testing.assert_allclose(PoseFeatures(sample.skeleton, "quaternion").compute(pose), quats[:, :3].ravel(),
                               atol=1e-12)
    np.testing.assert_allclose(PoseFeatures(sample.skeleton, "matrix").compute(pose),
                               (relative.as_matrix() - np.eye(3)).ravel(), atol=1e-12)
    np.testing.assert_allclose(PoseFeatures(sample.skeleton, "euler").compute(pose),
                               relative.as_euler("XYZ").ravel(), atol=1e-9)
    moved = pose.copy()
    moved.rotation[sample.skeleton.root_joint] = Rotation.from_rotvec([0.3, 1.0, 0.2]).as_quat()
    moved.rotation[joints] *= -1  # the same rotations
    np.testing.assert_allclose(PoseFeatures(sample.skeleton).compute(moved),
                               PoseFeatures(sample.skeleton).compute(pose), atol=1e-12)


def test_euler_angles_rebuild_the_matrix():
    turns = Rotation.random(50, random_state=1)
    np.testing.assert_allclose(Rotation.from_euler("XYZ", euler_xyz(turns.as_matrix())).as_matrix(),
                               turns.as_matrix(), atol=1e-12)


def test_unknown_kind_is_refused(sample):
    with pytest.raises(ValueError, match="pose feature kind"):
        PoseFeatures(sample.skeleton, "axis-angle")
