"""Invalid parameters fail at construction with the field and value named;
TEST 4 perturbations follow the recipe and are reproducible."""
import numpy as np
import pytest

from controller.parameters import ControllerParameters, TrajectoryParameters
from cosim.reference.experiments import experiment
from plant.parameters import ActuatorParameters, ParameterError, VehicleParameters
from plant.stepping import PLANT, Stepper


def test_non_positive_definite_mass_matrix_is_rejected():
    M = np.array(VehicleParameters().M)
    M[0, 0] = -1.0
    with pytest.raises(ParameterError, match=r"M: must be positive definite.*smallest eigenvalue"):
        VehicleParameters(M=M)


def test_asymmetric_mass_matrix_is_rejected_naming_the_entries():
    M = np.array(VehicleParameters().M)
    M[1, 4] = 99.0
    with pytest.raises(ParameterError, match=r"M\[2,5\] = 99"):
        VehicleParameters(M=M)


def test_non_hurwitz_actuator_is_rejected():
    with pytest.raises(ParameterError, match=r"H\[3\].*Hurwitz.*got 2\.0"):
        ActuatorParameters(H=(-2, -2, 2, -2, -2, -2))


@pytest.mark.parametrize("field", ["a", "b", "lam", "k", "Kp"])
def test_negative_gain_is_rejected(field):
    with pytest.raises(ParameterError, match=rf"{field}: gain must be > 0, got -1"):
        ControllerParameters(**{field: -1.0})


def test_a_not_above_b_is_rejected():
    with pytest.raises(ParameterError, match=r"a > b.*a = 900.0 <= b = 1000.0"):
        ControllerParameters(a=900.0)


def test_non_finite_and_misshaped_values_are_rejected():
    with pytest.raises(ParameterError, match=r"DL: all entries must be finite"):
        VehicleParameters(DL=(70, np.nan, 100, 30, 50, 50))
    with pytest.raises(ParameterError, match=r"rG: expected shape \(3,\)"):
        VehicleParameters(rG=(0.2, 0.2))
    with pytest.raises(ParameterError, match=r"axis: must be a nonzero vector"):
        TrajectoryParameters(axis=(0, 0, 0))


def test_unknown_names_are_rejected_with_the_choices():
    with pytest.raises(ParameterError, match=r"integrator: 'ode45' is unknown.*dopri5"):
        experiment("TEST3", integrator="ode45")
    with pytest.raises(ParameterError, match=r"TEST 'TEST9' is unknown.*TEST1"):
        experiment("TEST9")
    with pytest.raises(ParameterError, match=r"attitude_reference: 'quat' is unknown"):
        experiment("TEST3", **{"controller.attitude_reference": "quat"})
    with pytest.raises(ParameterError, match=r"ControllerParameters has no field 'gain'"):
        experiment("TEST3", **{"controller.gain": 3})
    with pytest.raises(ParameterError, match=r"Ts: must be a finite number > 0"):
        experiment("TEST3", Ts=0.0)
    with pytest.raises(ValueError, match=r"integrator 'rk45' is unknown"):
        Stepper(PLANT, 13, "rk45")


def test_t_end_must_be_a_whole_number_of_samples():
    with pytest.raises(ParameterError, match=r"t_end: 1.00001 is not a whole number"):
        experiment("TEST3", t_end=1.00001)


def test_test4_perturbation_follows_the_recipe():
    nominal = VehicleParameters()
    seen = []
    for seed in range(20):
        v, f = nominal.perturbed(seed)
        F = np.array(f["M"])
        assert np.array_equal(F, F.T)
        assert np.all((F >= 0.7) & (F <= 1.3))
        assert np.allclose(v.M, nominal.M * F)
        assert np.linalg.eigvalsh(v.M)[0] > 0
        for k in ("DL", "DQ", "rG", "rB"):
            fk = np.array(f[k])
            assert np.all((fk >= 0.7) & (fk <= 1.3))
            assert np.allclose(getattr(v, k), getattr(nominal, k) * fk)
        assert v.W == pytest.approx(nominal.W * f["W"]) and v.B == pytest.approx(nominal.B * f["B"])
        seen.append(F[0, 1])
    assert len(set(seen)) == 20  # seeds give different draws
    v1, _ = nominal.perturbed(7)
    v2, _ = nominal.perturbed(7)
    assert np.array_equal(v1.M, v2.M) and v1.W == v2.W
