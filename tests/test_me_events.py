"""Model exchange with events (cosim/fmi/events.py, cosim/fmi/fmi2.py): the
bouncing balls of tests/cfmus (CBouncingBall, FMI 2.0; CBouncingBall3, FMI
3.0) run through the master against the ball's closed-form solution and
against fmusim.

The fmusim figures are from the Reference FMUs' fmusim 0.0.39 (CVODE):

    fmusim --interface-type me --solver cvode --tolerance 1e-10
           --output-interval 0.01 --stop-time 3 CBouncingBall.fmu

(the same for CBouncingBall3.fmu, and with ``--start-value t_kick 2.8
--start-value v_kick 4 --stop-time 4.5`` and ``--start-value t_kick 1.2345
--start-value v_kick 12 --start-value h_max 5``); both FMUs give the same
figures as the Reference FMUs' own BouncingBall (FMI 2.0 and 3.0) to every
printed digit.  CVODE at a relative tolerance of 1e-10 is off the exact
bounce times by up to 7e-9 s; this master's, located to 4 eps (|t| + |h|)
on steps that RK4 integrates exactly (the flight is a parabola), are off
by less than 1e-13 s (measured: 2e-14 s).
"""
from __future__ import annotations

import math
import re
import sys

import numpy as np
import pytest

from cfmus.cbuild import C_FMUS, build_c_fmu
from cosim.fmi.events import crossed, locate_crossing, time_tolerance
from cosim.master import Execution, SimulationError
from cosim.scenario import load_scenario

G, E, V_MIN = 9.81, 0.7, 0.1  # the FMUs' defaults (those of the Reference BouncingBall)
DBL_MIN = sys.float_info.min  # the height of a ball just off the floor after a bounce
OUTPUTS = ("h", "v", "bounces", "t_bounce", "apex")
BALLS = ("CBouncingBall", "CBouncingBall3")

#: fmusim: the bounce instants (s) of the default ball, dropped from 1 m
FMUSIM_BOUNCES = (0.45152364094582, 1.083656738236224, 1.526149906270056, 1.83589512379756,
                  2.052716775932683, 2.204491932240236, 2.310734541391414, 2.385104367421762,
                  2.437163245120844, 2.473604458741499, 2.499113307073909)
#: fmusim: (h (m), v (m/s)) of the default ball at given instants (s)
FMUSIM_STATES = {0.5: (0.1387798803738008, 2.62505976005344),
                 1.0: (0.225059760375097, -2.279940239946561),
                 1.5: (0.05340238930986375, -1.913898408471897),
                 2.0: (0.04243354732186692, -0.5463586313853349),
                 2.45: (0.001486237761135757, 0.05281559002721542),
                 3.0: (DBL_MIN, 0.0)}
#: fmusim with the resting ball kicked up at 4 m/s at t = 2.8 s: its next
#: bounces and (h, v) at given instants
FMUSIM_KICKED_BOUNCES = (3.615494393448771, 4.18634046880655)
FMUSIM_KICKED_STATES = {3.0: (0.6037999999071086, 2.037999999999993),
                        3.5: (0.3965499998920474, -2.867000000000009),
                        4.0: (0.3514381241643921, -0.972000000454842),
                        4.5: (0.1322074920204927, -1.1170000013948)}
#: fmusim with a kick of 12 m/s at t = 1.2345 s under a ceiling at 5 m: the
#: instant the ball reaches it and the FMU asks to terminate
FMUSIM_CEILING = 1.73597610250119
#: fmusim's distance from the exact figures (CVODE at rtol 1e-10) is up to
#: 7e-9 s on the bounces and 4e-8 m/s on the velocities
FMUSIM_TOL = 1e-7


class Ball:
    """The closed-form ball: a parabola between bounces, ``v := -e v`` at
    each, resting once a rebound is slower than ``v_min``."""

    def __init__(self, t0: float = 0.0, h0: float = 1.0, v0: float = 0.0, g: float = G,
                 e: float = E, v_min: float = V_MIN) -> None:
        self.g, self.e, self.v_min = g, e, v_min
        # flights as (start, h, v); the last one may be a rest (v = 0 at h = DBL_MIN)
        self.flights = [(t0, h0, v0)]
        self.bounces: list[float] = []
        t, h, v = t0, h0, v0
        while h > DBL_MIN or v > 0.0:
            tau = (v + math.sqrt(v * v + 2.0 * g * h)) / g
            t, v = t + tau, -e * (v - g * tau)
            self.bounces.append(t)
            h, v = DBL_MIN, (v if v >= v_min else 0.0)
            self.flights.append((t, h, v))

    def state(self, t: float) -> tuple[float, float]:
        t0, h0, v0 = [f for f in self.flights if f[0] <= t][-1]
        if h0 == DBL_MIN and v0 == 0.0:
            return DBL_MIN, 0.0
        tau = t - t0
        return h0 + v0 * tau - 0.5 * self.g * tau * tau, v0 - self.g * tau


@pytest.fixture(scope="module")
def balls(tmp_path_factory):
    """The two bouncing-ball FMUs, built once: model identifier -> path."""
    out = tmp_path_factory.mktemp("balls")
    return {f.model_identifier: build_c_fmu(f, out) for f in C_FMUS
            if f.model_identifier in BALLS}


def simulate(fmu, stop=3.0, step=0.01, integrator="rk4", substeps=1, h0=None, **parameters):
    """The ball alone in the master (dropped from ``h0``, default 1 m), every
    output recorded at every step."""
    def table(values):
        return "{ " + ", ".join(f"{k} = {float(v)!r}" for k, v in values.items()) + " }"

    record = ", ".join(f'"ball.{n}"' for n in OUTPUTS)
    text = (f'[experiment]\nstop = {stop!r}\nstep = {step!r}\noutput_interval = {step!r}\n'
            f'record = [{record}]\n'
            f'[components.ball]\nfmu = "{fmu}"\ninterface = "model-exchange"\n'
            f'integrator = "{integrator}"\nsubsteps = {substeps}\n'
            f'parameters = {table(parameters)}\nstart = {table({} if h0 is None else {"h": h0})}\n')
    sc = load_scenario(text=text)
    return Execution(sc.components, sc.connections, sc.settings).run()


def at(res, t: float) -> int:
    """The row of the recorded instant ``t``."""
    i = int(np.argmin(np.abs(res.t - t)))
    assert abs(res.t[i] - t) < 1e-9, (t, res.t[i])
    return i


def bounce_times(res) -> np.ndarray:
    """The instants of the bounces, read from t_bounce (one bounce a step at most)."""
    n, t_bounce = res["ball.bounces"], res["ball.t_bounce"]
    new = np.flatnonzero(np.diff(n) > 0) + 1
    assert np.all(np.diff(n)[new - 1] == 1), "two bounces in one step: use a shorter step"
    return t_bounce[new]


# -- the bounces and the heights, against fmusim and the closed form -----------------------


@pytest.mark.parametrize("name", BALLS)
def test_bounce_instants_match_fmusim_and_the_exact_ones(balls, name):
    """The eleven bounces before the ball comes to rest, located within the
    macro step: within fmusim's own error (7e-9 s) of fmusim's instants,
    and within 1e-13 s of the exact ones (a bounce found at the end of its
    step instead would be up to 10 ms late)."""
    res = simulate(balls[name])
    got = bounce_times(res)
    assert len(got) == len(FMUSIM_BOUNCES) == 11
    np.testing.assert_allclose(got, FMUSIM_BOUNCES, rtol=0, atol=FMUSIM_TOL)
    np.testing.assert_allclose(got, Ball().bounces, rtol=0, atol=1e-13)
    assert res["ball.bounces"][-1] == 11


@pytest.mark.parametrize("name", BALLS)
def test_heights_and_velocities_match_fmusim(balls, name):
    """The state between bounces, on the way up and down and at rest."""
    res = simulate(balls[name])
    exact = Ball()
    for t, (h, v) in FMUSIM_STATES.items():
        i = at(res, t)
        assert res["ball.h"][i] == pytest.approx(h, abs=FMUSIM_TOL), t
        assert res["ball.v"][i] == pytest.approx(v, abs=FMUSIM_TOL), t
        assert np.allclose((res["ball.h"][i], res["ball.v"][i]), exact.state(t),
                           rtol=0, atol=1e-12), t
    assert res["ball.h"][-1] == DBL_MIN and res["ball.v"][-1] == 0.0  # at rest on the floor


def test_fmi2_and_fmi3_balls_run_identically(balls):
    """The same C model behind both FMI versions: the same numbers to the bit."""
    a, b = simulate(balls["CBouncingBall"]), simulate(balls["CBouncingBall3"])
    assert np.array_equal(a.data, b.data)


# -- where the events fall: several in a step, at a step boundary -------------------------


@pytest.mark.parametrize("step, substeps", [(0.25, 1), (0.5, 4), (1.5, 1)])
def test_several_events_in_one_macro_step_are_each_located(balls, step, substeps):
    """Late in the run several bounces fall into one macro step (a 1.5 s
    step holds seven): each is located and the flight after it integrated,
    so the state at the step's end is the exact one to 1e-12, as with a
    10 ms step; a bounce taken at the end of its step would leave the ball
    under the floor or falling."""
    res = simulate(balls["CBouncingBall"], stop=3.0, step=step, substeps=substeps)
    exact = Ball()
    for i, t in enumerate(res.t):
        h, v = exact.state(t)
        assert res["ball.h"][i] == pytest.approx(h, abs=1e-12), t
        assert res["ball.v"][i] == pytest.approx(v, abs=1e-12), t
    assert res["ball.bounces"][-1] == 11
    assert res["ball.t_bounce"][-1] == pytest.approx(exact.bounces[-1], abs=1e-12)


def test_all_bounces_in_a_single_macro_step(balls):
    """One step of 3 s: eleven events within it, the ball at rest at its end."""
    res = simulate(balls["CBouncingBall3"], stop=3.0, step=3.0)
    assert len(res.t) == 2
    assert res["ball.bounces"][-1] == 11
    assert res["ball.t_bounce"][-1] == pytest.approx(FMUSIM_BOUNCES[-1], abs=FMUSIM_TOL)
    assert res["ball.h"][-1] == DBL_MIN and res["ball.v"][-1] == 0.0


@pytest.mark.parametrize("dh, bounced_by_the_boundary", [(-2.0 ** -40, True), (0.0, True),
                                                          (2.0 ** -40, False)])
def test_an_event_at_a_macro_step_boundary_is_handled_once(balls, dh, bounced_by_the_boundary):
    """Euler with g = -8 m/s2 and steps of 1/8 s is exact in binary: from
    h(0) = 1.25 m the ball is at h = 0 exactly at t = 0.625 s, the end of the
    fifth macro step, falling at 5 m/s.  2**-40 m lower it crosses the floor
    just before that boundary, 2**-40 m higher just after it: the bounce is
    then handled in the step that ends there or in the next one, once, at
    0.625 s to within 1e-12 s, and the flight after it is the same."""
    res = simulate(balls["CBouncingBall"], stop=1.0, step=0.125, integrator="euler",
                   g=-8.0, h0=1.25 + dh)
    i = at(res, 0.625)
    assert res["ball.bounces"][i] == (1 if bounced_by_the_boundary else 0)
    assert res["ball.bounces"][i + 1] == res["ball.bounces"][-1] == 1
    assert res["ball.t_bounce"][-1] == pytest.approx(0.625, abs=1e-12)
    # the rebound, 0.7 * 5 m/s, then one Euler step of 1/8 s
    assert res["ball.v"][i + 1] == pytest.approx(3.5 - 8.0 * 0.125, abs=1e-11)
    assert res["ball.h"][i + 1] == pytest.approx(3.5 * 0.125, abs=1e-11)


# -- time events, step events, termination --------------------------------------------------


def test_a_time_event_kicks_the_resting_ball_at_its_instant(balls):
    """At rest since 2.499 s, the ball is kicked up at 4 m/s at t = 2.8 s
    (a time event, on the grid): it bounces twice more where fmusim says, and
    its state matches fmusim's between the bounces."""
    res = simulate(balls["CBouncingBall"], stop=4.5, t_kick=2.8, v_kick=4.0)
    got = bounce_times(res)[-2:]
    np.testing.assert_allclose(got, FMUSIM_KICKED_BOUNCES, rtol=0, atol=FMUSIM_TOL)
    np.testing.assert_allclose(got, Ball(2.8, DBL_MIN, 4.0).bounces[:2], rtol=0, atol=1e-12)
    for t, (h, v) in FMUSIM_KICKED_STATES.items():
        i = at(res, t)
        assert res["ball.h"][i] == pytest.approx(h, abs=FMUSIM_TOL), t
        assert res["ball.v"][i] == pytest.approx(v, abs=FMUSIM_TOL), t


@pytest.mark.parametrize("t_kick", [1.2345, 2.81234567])
def test_a_time_event_between_grid_points_ends_the_step_at_its_instant(balls, t_kick):
    """A kick between two grid points (in flight, or from rest): the
    integrator steps to the kick's instant exactly, so the state at the next
    grid points is the exact flight from there (to 1e-12), not from a grid
    point (1e-2 m/s off)."""
    res = simulate(balls["CBouncingBall"], stop=3.5, t_kick=t_kick, v_kick=3.0)
    h_kick = Ball().state(t_kick)[0]
    after = Ball(t_kick, h_kick, 3.0)
    for i in np.flatnonzero((res.t > t_kick) & (res.t < t_kick + 0.3)):
        h, v = after.state(res.t[i])
        assert res["ball.h"][i] == pytest.approx(h, abs=1e-12), res.t[i]
        assert res["ball.v"][i] == pytest.approx(v, abs=1e-12), res.t[i]


@pytest.mark.parametrize("step, substeps", [(0.01, 1), (0.01, 2)])
def test_a_step_event_takes_the_height_at_the_first_step_past_the_apex(balls, step, substeps):
    """fmi2CompletedIntegratorStep, called after every integrator step, asks
    for Event Mode at the first step whose v <= 0 after a step with v > 0;
    the FMU then records h there: the height at the first integrator step
    after the exact apex of the first rebound (0.7676 s)."""
    res = simulate(balls["CBouncingBall"], stop=1.0, step=step, substeps=substeps)
    exact = Ball()
    t1 = exact.bounces[0]
    t_apex = t1 + E * t1  # rising at E g t1 after the bounce
    h_sub = step / substeps
    t_step = math.ceil(t_apex / h_sub) * h_sub
    assert t_step - t_apex < h_sub
    i = at(res, math.ceil(t_apex / step) * step)
    assert res["ball.apex"][i - 1] == 0.0
    assert res["ball.apex"][i] == pytest.approx(exact.state(t_step)[0], abs=1e-12)
    assert res["ball.apex"][i] < exact.state(t_apex)[0]  # not the top itself


def test_the_fmus_request_to_terminate_ends_the_run_at_the_ceiling(balls):
    """Kicked up at 12 m/s under a ceiling at 5 m, the ball reaches it at
    the instant fmusim gives (and the exact one), the FMU asks to terminate:
    the run ends there, normally (no error: the model said it is done), with
    the steps before, the component, the instant and the FMU's own
    explanation in the result."""
    res = simulate(balls["CBouncingBall"], t_kick=1.2345, v_kick=12.0, h_max=5.0)
    message = res.stats["terminated"]
    assert res.failure is None
    assert "component ball: the FMU requested termination at t = " in message
    assert "the ball reached the ceiling h_max = 5 m" in message
    t_stop = float(re.search(r"termination at t = (\S+) s", message).group(1))
    h_kick = Ball().state(1.2345)[0]
    tau = (12.0 - math.sqrt(144.0 - 2.0 * G * (5.0 - h_kick))) / G
    assert t_stop == pytest.approx(FMUSIM_CEILING, abs=FMUSIM_TOL)
    assert t_stop == pytest.approx(1.2345 + tau, abs=1e-8)  # the message's 9 digits
    assert res.t[-1] == pytest.approx(1.73) and np.all(res["ball.h"] < 5.0)


def test_a_run_ended_by_its_fmu_exits_0_with_the_reason_and_its_results(balls, tmp_path,
                                                                        capsys):
    """``auv-cosim run``: exit 0, the results written, the reason printed."""
    from cosim.cli import main

    text = f"""[experiment]
stop = 3.0
step = 0.01
output_interval = 0.01
record = ["ball.h"]
[components.ball]
fmu = "{balls['CBouncingBall']}"
interface = "model-exchange"
parameters = {{ t_kick = 1.2345, v_kick = 12.0, h_max = 5.0 }}
"""
    (tmp_path / "ball.toml").write_text(text)
    assert main(["run", str(tmp_path / "ball.toml"), "--no-plots", "--out",
                 str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "ended before stop = 3 s: component ball: the FMU requested termination at t = " in out
    with np.load(tmp_path / "out" / "result.npz") as z:
        assert z["data"][-1, 0] == pytest.approx(1.73)


def test_a_model_that_chatters_is_stopped_with_a_message(balls):
    """e = 0.1 and no v_min: the bounces come ever faster and pile up at
    t = 0.552 s (a Zeno point); the run stops there instead of hanging."""
    with pytest.raises(SimulationError, match=r"component ball: more than 1000 events between "
                                              r"t = 0\.55\d* s and 0\.56\d* s .* chatters"):
        simulate(balls["CBouncingBall"], stop=1.0, e=0.1, v_min=0.0)


# -- the root finder -------------------------------------------------------------------------


def test_the_crossing_is_located_to_the_tolerance_in_a_few_calls():
    """A falling parabola from 1 m (the ball's first drop): Illinois finds
    sqrt(2/g) to 100 eps in under ten calls, on the side where h <= 0."""
    calls = []

    def z(t):
        calls.append(t)
        return np.array([1.0 - 0.5 * G * t * t])

    tol = time_tolerance(0.5, 0.1)
    t, zt = locate_crossing(z, 0.4, z(0.4), 0.5, z(0.5), tol)
    assert abs(t - math.sqrt(2.0 / G)) <= tol
    assert zt[0] <= 0.0 and len(calls) - 2 < 10


def test_the_earliest_of_several_crossings_is_found():
    """Two indicators cross in the bracket, the second first; a third keeps
    its domain."""
    def z(t):
        return np.array([0.8 - t, t - 0.3, 1.0])

    t, zt = locate_crossing(z, 0.0, z(0.0), 1.0, z(1.0), 1e-13)
    assert t == pytest.approx(0.3, abs=1e-13) and crossed(z(0.0), zt)


def test_a_jumping_indicator_is_located_by_bisection():
    """An indicator that jumps from +1 to -1 at t = 1/3 gives regula falsi
    nothing to interpolate: the bisection fallback still closes in."""
    def z(t):
        return np.array([1.0 if t < 1.0 / 3.0 else -1.0])

    t, zt = locate_crossing(z, 0.0, z(0.0), 1.0, z(1.0), 1e-12)
    assert 1.0 / 3.0 <= t < 1.0 / 3.0 + 1e-12 and zt[0] == -1.0


def test_zero_is_the_domain_below():
    """FMI's domains are z > 0 and z <= 0: reaching 0 from above is a
    crossing, leaving 0 downwards is not."""
    assert crossed(np.array([1.0]), np.array([0.0]))
    assert not crossed(np.array([0.0]), np.array([-1.0]))
    assert crossed(np.array([0.0]), np.array([1e-300]))
