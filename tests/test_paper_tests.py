"""The paper's TESTs 1-4 through the monolithic reference (20 s each, at the
paper's Ts = 0.2 ms with ode5: about a second per run compiled)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cosim.reference.monolithic import simulate

STEADY_POSITION = 5e-4  # m, the zoom of the paper's Fig. 6
STEADY_ETA = 1e-3  # 1 - |eta~|


def attitude_distance(q, q_target):
    """Rotation angle between two attitudes (q and -q are the same one)."""
    return 2.0 * np.arccos(min(1.0, abs(float(np.dot(q, q_target)))))


@pytest.fixture(scope="module")
def test1():
    return simulate("TEST1")


@pytest.fixture(scope="module")
def test2():
    return simulate("TEST2")


@pytest.fixture(scope="module")
def test3():
    return simulate("TEST3")


def test_test1_fossens_reference_turns_the_long_way(test1):
    yaw = np.unwrap(test1.euler[:, 2])
    assert np.rad2deg(yaw[-1]) == pytest.approx(270.0, abs=0.1)
    assert np.rad2deg(yaw.min()) > -1.0  # never turned the other way
    q_d = test1.q_d[-1]
    assert attitude_distance(test1.quat[-1], q_d) < 1e-3
    assert test1.eta_tilde[-1] > 0.999  # q -> +q_d


def test_test2_proposed_reference_turns_the_short_way(test2):
    yaw = np.unwrap(test2.euler[:, 2])
    assert np.rad2deg(yaw[-1]) == pytest.approx(-90.0, abs=0.1)
    assert np.rad2deg(yaw.max()) < 1.0
    assert attitude_distance(test2.quat[-1], test2.q_d[-1]) < 1e-3
    assert test2.eta_tilde[-1] < -0.999  # q -> -q_d: the same attitude


def test_test3_converges_and_stays_within_the_papers_bounds(test3):
    w = test3.window(10.0)
    assert np.max(np.linalg.norm(test3.e_r[w], axis=1)) < STEADY_POSITION
    assert np.max(1.0 - np.abs(test3.eta_tilde[w])) < STEADY_ETA
    # and it has actually tracked the 2, 3, 4 m / 150 deg manoeuvre
    assert np.allclose(test3.r[-1], [2, 3, 4], atol=STEADY_POSITION)


def test_test3_quaternion_norm_stays_one(test3):
    assert np.max(np.abs(np.linalg.norm(test3.quat, axis=1) - 1.0)) < 1e-9


def test_test3_forces_are_continuous(test3):
    """tau is the actuator's state: over one sample it cannot move more than
    Ts * |H tau + cmd| allows (a jump would break this bound)."""
    Ts = test3.experiment.Ts
    H = test3.experiment.actuator.H
    jump = np.abs(np.diff(test3.tau, axis=0))
    bound = Ts * (np.abs(H * test3.tau[:-1]) + np.abs(test3.cmd[:-1]))
    assert np.all(jump <= bound * (1 + 1e-9) + 1e-12)
    assert np.max(np.abs(test3.cmd)) == pytest.approx(2200.0)  # the law does switch


def test_test3_sliding_accuracy_is_second_order_small(test3):
    """After reaching, |sigma| stays far below what a first-order sliding
    mode with the same Ts gives (O(Ts) ~ a Ts / m = 1e-2 in velocity)."""
    w = test3.window(10.0)
    assert np.max(np.abs(test3.sigma[w])) < 1e-4


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_test4_perturbed_plant_keeps_the_steady_state_bound(seed, tmp_path):
    res = simulate("TEST4", seed=seed)
    w = res.window(10.0)
    assert np.max(np.linalg.norm(res.e_r[w], axis=1)) < STEADY_POSITION
    assert np.max(1.0 - np.abs(res.eta_tilde[w])) < STEADY_ETA
    # the perturbed parameters are recorded with the result
    assert res.perturbation is not None and res.experiment.seed == seed
    assert res.vehicle["W"] != pytest.approx(1850.0)
    paths = res.save(tmp_path)
    meta = json.loads(str(np.load(paths["npz"])["metadata"]))
    assert meta["experiment"]["seed"] == seed
    assert np.allclose(meta["vehicle"]["M"], np.array(res.vehicle["M"]))
    nominal_M = np.array(meta["experiment"]["vehicle"]["M"])
    assert np.allclose(np.array(meta["perturbation"]["M"]) * nominal_M, meta["vehicle"]["M"])


def test_independent_weight_and_buoyancy_exceed_the_controllers_authority():
    """Why TEST 4 perturbs W and B by one factor: drawn independently (seed 1:
    W - B = -588 N), holding the vehicle needs |H tau| > a and the bound fails."""
    res = simulate("TEST4", seed=1, buoyancy="independent")
    assert res.vehicle["W"] - res.vehicle["B"] < -500
    w = res.window(10.0)
    assert np.max(np.abs(res.e_r[w])) > 10 * STEADY_POSITION


def test_uncompiled_kernels_give_the_compiled_result():
    """The same functions run without numba (NUMBA_DISABLE_JIT=1)."""
    code = (
        "import numpy as np, sys; from cosim.reference.monolithic import simulate; "
        "r = simulate('TEST3', t_end=0.02); np.save(sys.argv[1], np.c_[r.r, r.quat, r.nu, r.tau])"
    )
    out = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"plain_{os.getpid()}.npy")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", code, out], check=True, env=env)
    plain = np.load(out)
    os.remove(out)
    r = simulate("TEST3", t_end=0.02)
    compiled = np.c_[r.r, r.quat, r.nu, r.tau]
    assert plain.shape == compiled.shape
    assert np.max(np.abs(plain - compiled)) < 1e-12 * (1 + np.max(np.abs(compiled)))
    assert np.max(np.abs(compiled[-1, 13:])) > 1.0  # something happened
