"""The runtime's quaternion math against scipy.spatial.transform."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from artprt.runtime.transforms import RigidPartWork, polar_rotation, quat_slerp, quat_to_matrix, rigid_part, trs_to_matrix

quaternions = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=200, deadline=None)
@given(quaternions, quaternions, st.floats(0, 1))
def test_slerp_matches_scipy(a, b, alpha):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    assume(abs(np.dot(a, b)) > 1e-6)  # a half turn apart, two shortest paths: either is right
    ours = quat_slerp(a[None], b[None], np.array([alpha]))[0]
    theirs = Slerp([0, 1], Rotation.from_quat([a, b]))([alpha])
    assert np.allclose(Rotation.from_quat(ours).as_matrix(), theirs.as_matrix(), atol=1e-6)
    assert np.isclose(np.linalg.norm(ours), 1.0)


def test_quat_to_matrix_matches_scipy_in_batch():
    rotations = Rotation.random(500, random_state=1)
    assert np.allclose(quat_to_matrix(rotations.as_quat()), rotations.as_matrix(), atol=1e-12)


def test_trs_is_translate_rotate_scale():
    r = Rotation.from_euler("xyz", [10, 20, 30], degrees=True)
    m = trs_to_matrix(np.array([1.0, 2, 3]), r.as_quat(), np.array([2.0, 3, 4]))
    point = np.array([0.5, -1.0, 2.0])
    assert np.allclose(m[:3, :3] @ point + m[:3, 3], r.apply(point * [2, 3, 4]) + [1, 2, 3])


def test_rigid_part_removes_scale_and_keeps_translation():
    r = Rotation.from_euler("y", 40, degrees=True).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r @ np.diag([0.01, 0.02, 0.03])
    m[:3, 3] = (4, 5, 6)
    frame = rigid_part(m)
    assert np.allclose(frame[:3, :3], r)
    assert np.allclose(frame[:3, 3], (4, 5, 6))


def test_a_frame_takes_the_rigid_part_without_the_svd():
    """RigidPartWork (the runtime's, once a frame) equals rigid_part (the SVD, which the
    bake keys rely on): by Newton's iteration for rotations times any scale or shear,
    by the SVD itself for a mirrored block, and again when the block repeats."""
    rng = np.random.default_rng(4)
    turns = Rotation.random(40, random_state=4).as_matrix()
    blocks = [t * s for t, s in zip(turns[:10], np.geomspace(0.01, 100, 10))]  # armatures scale by 100 or 0.01
    blocks += [t @ np.diag(rng.uniform(0.3, 3.0, 3)) @ u for t, u in zip(turns[10:25], turns[25:])]  # shear
    blocks += [turns[0] @ np.diag([1.0, 1.0, -2.0])]  # mirrored: no proper polar factor
    frame = RigidPartWork()
    for block in blocks:
        matrix = np.eye(4)
        matrix[:3, :3], matrix[:3, 3] = block, rng.normal(size=3)
        expected = rigid_part(matrix)
        for translation in (matrix[:3, 3].copy(), rng.normal(size=3)):  # the block repeats, the origin moves
            matrix[:3, 3] = translation
            expected[:3, 3] = translation
            np.testing.assert_allclose(frame.update(matrix, np.empty((4, 4))), expected, rtol=0, atol=1e-14)
    assert polar_rotation(blocks[-1].ravel().tolist()) is None
