"""Cavity walls (Eqs. 7, 8) and their relative motion."""

import numpy as np
import pytest

from refdem.model import geometry


def test_side_wall_overlap_and_normal_in_xz_plane():
    pos = np.array([[0.026, 0.01, 0.0], [0.001, 0.02, -0.028], [0.003, 0.0, 0.004]])
    ov, n = geometry.side_wall(pos, 0.001, 0.0, 0.03, 0.003)
    # Eq. (8) with the radial distance in the x-z plane (y is the cavity axis)
    np.testing.assert_allclose(ov, [0.025 + 0.003 - 0.03, 0.028 + 0.003 - 0.03,
                                    np.hypot(0.002, 0.004) + 0.003 - 0.03], rtol=1e-12)
    np.testing.assert_allclose(n[0], [1, 0, 0])
    np.testing.assert_allclose(n[1], [0, 0, -1])
    assert np.all(n[:, 1] == 0.0)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)


def test_particle_on_axis_gives_no_nan():
    pos = np.array([[0.5, 0.01, 0.0]])
    ov, n = geometry.side_wall(pos, 0.5, 0.0, 0.03, 0.003)
    assert np.all(np.isfinite(n)) and ov[0] == pytest.approx(0.003 - 0.03)


def test_floor_and_lid():
    pos = np.array([[0.0, 0.0029, 0.0], [0.0, 0.0275, 0.0]])
    ov, n = geometry.floor(pos, 0.003)
    np.testing.assert_allclose(ov, [1e-4, 0.003 - 0.0275])
    np.testing.assert_allclose(n[0], [0, -1, 0])
    ov, n = geometry.lid(pos, 0.03, 0.003)
    np.testing.assert_allclose(ov, [0.0029 + 0.003 - 0.03, 0.0275 + 0.003 - 0.03])
    np.testing.assert_allclose(n[1], [0, 1, 0])


def test_wall_relative_motion_uses_the_primary_velocity_and_spin():
    n = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    vel = np.array([[0.3, 0.1, 0.0], [0.2, -0.5, 0.0]])
    omega = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 100.0]])
    rate, v_t = geometry.wall_relative_motion(n, vel, omega, 0.003, np.array([0.1, 0.1]))
    np.testing.assert_allclose(rate, [0.2, 0.5])
    np.testing.assert_allclose(v_t[0], [0.0, 0.1, 0.0], atol=1e-15)
    # floor contact: contact point velocity v + w x (r n) = (0.2 + 0.3, ., 0) minus wall (0.1)
    np.testing.assert_allclose(v_t[1], [0.2 + 100 * 0.003 - 0.1, 0.0, 0.0], atol=1e-12)


def test_inside_cavity():
    pos = np.array([[0.0, 0.01, 0.0], [0.031, 0.01, 0.0], [0.0, -0.001, 0.0], [0.0, 0.031, 0.0]])
    assert geometry.inside_cavity(pos, 0.0, 0.0, 0.03, 0.03).tolist() == [True, False, False, False]
