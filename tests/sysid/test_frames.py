"""Frame transforms: proper rotations, inverse pairs, attitude conjugation R' = M R M^T."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sysid.data import frames


@pytest.mark.parametrize("name", sorted(frames.FRAMES))
def test_transforms_are_proper_rotations_and_invert(name, rng):
    M = frames.rotation(name)
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(M), 1.0)
    p = rng.normal(size=(50, 3))
    np.testing.assert_allclose(frames.position_from_paper(name, frames.position_to_paper(name, p)), p, atol=1e-12)
    q = Rotation.random(50, random_state=1).as_quat()
    back = frames.quaternion_from_paper(name, frames.quaternion_to_paper(name, q))
    np.testing.assert_allclose(Rotation.from_quat(back).as_matrix(), Rotation.from_quat(q).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("name", sorted(frames.FRAMES))
def test_attitude_is_conjugated_and_nan_rows_survive(name):
    M = frames.rotation(name)
    q = Rotation.random(20, random_state=2).as_quat()
    q[3] = np.nan
    out = frames.quaternion_to_paper(name, q)
    assert np.isnan(out[3]).all()
    ok = np.arange(20) != 3
    expected = M @ Rotation.from_quat(q[ok]).as_matrix() @ M.T
    np.testing.assert_allclose(Rotation.from_quat(out[ok]).as_matrix(), expected, atol=1e-12)
    assert (out[ok, 3] >= 0).all()


def test_enu_up_is_paper_minus_z():
    np.testing.assert_array_equal(frames.position_to_paper("enu", np.array([[1.0, 2.0, 3.0]])), [[2.0, 1.0, -3.0]])
    with pytest.raises(ValueError, match="unknown frame 'xyz'"):
        frames.rotation("xyz")


@pytest.mark.parametrize("name", sorted(frames.FRAMES))
def test_position_only_stream_has_no_attitude_to_rotate(name, monkeypatch):
    calls = []
    monkeypatch.setattr(frames, "_matrix_quaternion", lambda M: calls.append(M))
    out = frames.quaternion_to_paper(name, np.full((7, 4), np.nan))
    assert out.shape == (7, 4) and np.isnan(out).all() and calls == []


def test_velocities_rotate_like_positions():
    v_enu = np.array([[1.0, 2.0, 3.0], [-0.5, 0.0, 0.25]])
    M = frames.rotation("enu")
    np.testing.assert_array_equal(frames.position_to_paper("enu", v_enu), v_enu @ M.T)
    np.testing.assert_array_equal(frames.position_from_paper("enu", frames.position_to_paper("enu", v_enu)), v_enu)
