"""Clip sampling: STEP, LINEAR and CUBICSPLINE written with pygltflib, at and between keys."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artprt.exporter import load_character
from rigs import two_bone_rig, write


def tip_angle(character, t):
    """Angle in degrees of joint 1 about +Z at time t."""
    pose = character.clip("bend").sample(t)
    return Rotation.from_quat(pose.rotation[tip(character)]).as_rotvec(degrees=True)[2]


def tip(character):
    return character.skeleton.names.index("tip")


def test_linear_slerps_between_keys_and_clamps(tmp_path):
    c = load_character(write(tmp_path, two_bone_rig(times=(0.5, 1.5), angles_deg=(0, 90))))
    assert c.clip("bend").duration == pytest.approx(1.5)
    for t, expected in [(0.0, 0), (0.5, 0), (0.75, 22.5), (1.0, 45), (1.5, 90), (9.0, 90)]:
        assert tip_angle(c, t) == pytest.approx(expected, abs=1e-4)


def test_linear_takes_the_short_way_round(tmp_path):
    c = load_character(write(tmp_path, two_bone_rig(times=(0, 1), angles_deg=(170, -170))))
    assert abs(tip_angle(c, 0.5)) == pytest.approx(180, abs=1e-3)


def test_step_holds_each_key(tmp_path):
    c = load_character(write(tmp_path, two_bone_rig(times=(0, 1, 2), angles_deg=(0, 30, 60),
                                                    interpolation="STEP")))
    for t, expected in [(0.0, 0), (0.99, 0), (1.0, 30), (1.5, 30), (2.0, 60), (3.0, 60)]:
        assert tip_angle(c, t) == pytest.approx(expected, abs=1e-4)


def test_cubicspline_is_hermite_with_scaled_tangents(tmp_path):
    times, angles = (0.0, 2.0), (0.0, 60.0)
    # Tangents in quaternion units per second for the z and w components.
    q = lambda deg: np.array([0, 0, np.sin(np.radians(deg) / 2), np.cos(np.radians(deg) / 2)])
    out_tangent = np.array([0, 0, 0.3, -0.05])
    in_tangent = np.array([0, 0, 0.1, -0.02])
    zero = np.zeros(4)
    c = load_character(write(tmp_path, two_bone_rig(
        times=times, angles_deg=angles, interpolation="CUBICSPLINE",
        tangents=([zero, in_tangent], [out_tangent, zero]))))
    pose = c.clip("bend").sample(0.5)
    s, dt = 0.25, 2.0
    h = (2 * s**3 - 3 * s**2 + 1) * q(0) + (s**3 - 2 * s**2 + s) * dt * out_tangent \
        + (-2 * s**3 + 3 * s**2) * q(60) + (s**3 - s**2) * dt * in_tangent
    assert np.allclose(pose.rotation[tip(c)], h / np.linalg.norm(h), atol=1e-6)
    assert tip_angle(c, 0.0) == pytest.approx(0, abs=1e-4)
    assert tip_angle(c, 2.0) == pytest.approx(60, abs=1e-4)


def test_untargeted_nodes_keep_rest_and_sampling_reuses_the_buffer(tmp_path):
    c = load_character(write(tmp_path, two_bone_rig()))
    pose = c.skeleton.rest_pose()
    pose.translation[:] = 99.0
    c.clip("bend").sample(0.5, out=pose)
    assert np.allclose(pose.translation, c.skeleton.rest.translation)
