"""Propositions 1 and 2: with the velocity equal to its reference (kinematics
only), the attitude and position errors decay at the designed rates."""
import numpy as np
import pytest

from controller.parameters import TrajectoryParameters
from controller.references import (
    attitude_error, fossen_attitude_reference, position_reference, proposed_attitude_reference,
)
from controller.trajectory import trajectory
from numerics.compiled import py_func
from numerics.integrators import rk_step, tableau
from plant.quaternion import Rquat, Uquat, quat_from_euler

K_GAIN, LAM = 2.0, 2.0
TRAJ = TrajectoryParameters().packed()  # TEST 3 profile A: q_d and r_d both move


def kinematics_under_reference(t, y, u, p, out):
    """``r_dot = R(q) nu1_r``, ``q_dot = 1/2 U(q) nu2_r`` (57), (58) or (27)."""
    r, q = y[0:3], y[3:7]
    r_d, r_d_dot, q_d, omega_d = trajectory(t, TRAJ)
    nu1_r, _ = position_reference(q, r, r_d, r_d_dot, LAM)
    if p == "fossen":
        nu2_r, _ = fossen_attitude_reference(q, q_d, omega_d, K_GAIN)
    else:
        nu2_r, _ = proposed_attitude_reference(q, q_d, omega_d, K_GAIN)
    out[0:3] = Rquat(q) @ nu1_r
    out[3:7] = 0.5 * Uquat(q) @ nu2_r


def integrate(y0, t_end, h=1e-3, reference="proposed"):
    tab = tableau("rk4")
    step = py_func(rk_step)
    y, y_new = np.array(y0, float), np.empty(7)
    K = np.zeros((tab.n_stages, 7))
    ts, ys = [0.0], [y.copy()]
    for k in range(int(round(t_end / h))):
        step(kinematics_under_reference, k * h, y, h, None, reference, tab.A, tab.B, tab.C, K, y_new)
        y[:] = y_new
        ts.append((k + 1) * h)
        ys.append(y.copy())
    return np.array(ts), np.array(ys)


def eta_tilde(ts, ys):
    return np.array([attitude_error(y[3:7], trajectory(t, TRAJ)[2])[0] for t, y in zip(ts, ys)])


def fitted_rate(ts, v):
    return -np.polyfit(ts, np.log(v), 1)[0]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_proposition_1_attitude_error_decays_at_rate_k_the_short_way(sign):
    # q and -q are the same attitude: eta~(0) < 0 must converge to -1
    y0 = np.r_[0.3, -0.2, 0.5, sign * quat_from_euler(0.4, -0.3, 1.0)]
    ts, ys = integrate(y0, 4.0)
    eta = eta_tilde(ts, ys)
    assert np.sign(eta[0]) == sign
    assert np.all(np.sign(eta) == sign)  # never crosses 0: the shorter rotation
    V = 1.0 - np.abs(eta)
    assert fitted_rate(ts, V) == pytest.approx(K_GAIN, rel=0.02)
    assert V[-1] == pytest.approx(V[0] * np.exp(-K_GAIN * ts[-1]), rel=1e-3)


def test_fossens_reference_drives_to_plus_q_d_the_long_way():
    y0 = np.r_[0.0, 0.0, 0.0, -quat_from_euler(0.4, -0.3, 1.0)]
    ts, ys = integrate(y0, 6.0, reference="fossen")
    eta = eta_tilde(ts, ys)
    assert eta[0] < 0 and eta[-1] > 0.999  # crossed to +q_d


def test_proposition_2_position_error_decays_at_rate_lambda():
    y0 = np.r_[0.3, -0.2, 0.5, quat_from_euler(0.4, -0.3, 1.0)]
    ts, ys = integrate(y0, 4.0)
    e_r = ys[:, 0:3] - np.array([trajectory(t, TRAJ)[0] for t in ts])
    for i in range(3):
        assert fitted_rate(ts, np.abs(e_r[:, i])) == pytest.approx(LAM, rel=0.02)
    assert np.allclose(e_r[-1], y0[0:3] * np.exp(-LAM * ts[-1]), rtol=1e-6, atol=0)
