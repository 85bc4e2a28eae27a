"""Invariants of the kinematics and dynamics at random states."""
import numpy as np

from conftest import random_quat
from plant.dynamics import body_acceleration, gvect, m2c
from plant.parameters import VehicleParameters
from plant.quaternion import (
    Rquat, Uquat, cross, euler_from_quat, quat_conj, quat_from_euler, quat_product, skew,
)


def fossen_gvect(W, B, theta, phi, r_bg, r_bb):
    """Restoring forces in Euler angles, Fossen's MSS/PythonVehicleSimulator gvect."""
    sth, cth = np.sin(theta), np.cos(theta)
    sphi, cphi = np.sin(phi), np.cos(phi)
    xg, yg, zg = r_bg
    xb, yb, zb = r_bb
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi,
        (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi,
        -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth,
    ])


def test_coriolis_matrix_is_skew_symmetric_and_does_no_work(rng):
    M = VehicleParameters().M
    for _ in range(100):
        nu = rng.normal(scale=2.0, size=6)
        C = m2c(M, nu)
        assert np.max(np.abs(C + C.T)) == 0.0
        assert abs(nu @ C @ nu) < 1e-12 * (1 + np.abs(nu) @ np.abs(C) @ np.abs(nu))


def test_rotation_matrix_is_orthonormal_with_unit_determinant(rng):
    for _ in range(100):
        R = Rquat(random_quat(rng))
        assert np.max(np.abs(R @ R.T - np.eye(3))) < 1e-14
        assert abs(np.linalg.det(R) - 1.0) < 1e-14


def test_rate_matrix_is_an_isometry_and_a_quaternion_product(rng):
    for _ in range(100):
        q = random_quat(rng)
        U = Uquat(q)
        w = rng.normal(size=3)
        assert np.max(np.abs(U.T @ U - np.eye(3))) < 1e-14
        assert np.max(np.abs(U.T @ q)) < 1e-15
        assert np.allclose(U @ w, quat_product(q, np.r_[0.0, w]), atol=1e-15)


def test_rotation_matrix_matches_the_quaternion_sandwich_and_zyx_euler_angles(rng):
    for _ in range(100):
        q = random_quat(rng)
        v = rng.normal(size=3)
        rotated = quat_product(quat_product(q, np.r_[0.0, v]), quat_conj(q))
        assert np.allclose(Rquat(q) @ v, rotated[1:], atol=1e-14)
        phi, theta, psi = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        c, s = np.cos, np.sin
        Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
        Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
        Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
        qe = quat_from_euler(phi, theta, psi)
        assert np.allclose(Rquat(qe), Rz @ Ry @ Rx, atol=1e-14)
        assert np.allclose(euler_from_quat(qe), [phi, theta, psi], atol=1e-12)


def test_skew_matrix_is_the_cross_product(rng):
    a, b = rng.normal(size=3), rng.normal(size=3)
    assert np.allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)
    assert np.allclose(cross(a, b), np.cross(a, b), atol=1e-15)


def test_restoring_forces_equal_fossens_euler_angle_vector(rng):
    v = VehicleParameters()
    for _ in range(100):
        phi, theta, psi = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        q = quat_from_euler(phi, theta, psi)
        expected = fossen_gvect(v.W, v.B, theta, phi, v.rG, v.rB)
        assert np.allclose(gvect(v.W, v.B, v.rG, v.rB, q), expected, atol=1e-12)


def test_restoring_forces_at_level_attitude_are_the_papers():
    v = VehicleParameters()
    g = gvect(v.W, v.B, v.rG, v.rB, np.array([1.0, 0, 0, 0]))
    assert np.allclose(g, [0, 0, -50, -100, 100, 0], atol=1e-12)


def test_body_acceleration_solves_the_equation_of_motion(rng):
    v = VehicleParameters()
    p = v.packed()
    for _ in range(20):
        q, nu, f = random_quat(rng), rng.normal(size=6), rng.normal(scale=100, size=6)
        nudot = body_acceleration(q, nu, f, p)
        D = np.diag(v.DL + v.DQ * np.abs(nu))
        residual = v.M @ nudot + m2c(v.M, nu) @ nu + D @ nu + gvect(v.W, v.B, v.rG, v.rB, q) - f
        assert np.max(np.abs(residual)) < 1e-10


def test_matrix_free_forms_equal_the_matrices(rng):
    """The integrators use C(nu) nu and R(q) nu1 without forming matrices;
    they must equal m2c(M, nu) @ nu and Rquat(q) @ nu1, and q_dot = 1/2 U(q) w."""
    from plant.dynamics import coriolis_force, kinematics

    M = VehicleParameters().M
    for _ in range(50):
        nu, q = rng.normal(size=6), random_quat(rng)
        assert np.allclose(coriolis_force(M, nu), m2c(M, nu) @ nu, rtol=1e-13, atol=1e-12)
        out = np.empty(7)
        kinematics(q, nu, out)
        assert np.allclose(out[0:3], Rquat(q) @ nu[0:3], atol=1e-14)
        assert np.allclose(out[3:7], 0.5 * Uquat(q) @ nu[3:6], atol=1e-14)
