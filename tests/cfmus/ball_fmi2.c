/*
 * CBouncingBall: the bouncing ball of ball_model.h as an FMI 2.0 Model
 * Exchange FMU in plain C: two continuous states (h, v), two event
 * indicators (the floor, the ceiling), a time event (the kick), a step
 * event (the apex) and a request to terminate (the ceiling).
 *
 * Value references (see ball_model.h and modelDescription.xml):
 *   0 time, 1 h, 2 der(h), 3 v, 4 der(v), 5 g, 6 e, 7 v_min, 8 h_max,
 *   9 t_kick, 10 v_kick, 11 bounces, 12 t_bounce, 13 apex, 14 gap (h_max - h).
 *
 * The calls that do not depend on the model are in fmi2_common.c.
 */
#include <string.h>

#include "ball_model.h"
#include "fmi2_common.h"

/* Must equal the guid attribute of modelDescription.xml; cbuild.py checks
 * that it does before compiling. */
#define MODEL_GUID "{3f6d2b71-8a4e-4c19-b05d-6e2a9c7d41f8}"

#define LOG_EVENTS "logEvents"

typedef struct {
    Instance fmi; /* first, see fmi2_common.h */
    BallState s;
} Ball;

static BallState *state_of(Instance *c) { return &((Ball *)c)->s; }

/* ------------------------------------------------------------------------
 * The model as the shared functions see it
 * --------------------------------------------------------------------- */

static void reset(Instance *c) { ball_reset(state_of(c)); }

static double *clock_of(Instance *c) { return &state_of(c)->time; }

static fmi2Status check_start(Instance *c)
{
    BallState *s = state_of(c);
    char why[256];
    if (ball_check_start(s, why, sizeof why) != NULL) {
        FAIL(c, "%s", why);
    }
    s->t_start = s->time;
    return fmi2OK;
}

/* Model Exchange only: fmi2DoStep is refused by the mode check before this. */
static fmi2Status do_step(Instance *c, double t, double h)
{
    (void)h;
    FAIL(c, "fmi2DoStep at t = %.17g s: CBouncingBall offers Model Exchange only", t);
}

static const char *const LOG_CATEGORIES[] = {LOG_EVENTS, LOG_ERROR, NULL};

const Fmi2Model FMI2_MODEL = {
    .identifier = "CBouncingBall",
    .guid = MODEL_GUID,
    .types = M(fmi2ModelExchange),
    .instance_size = sizeof(Ball),
    .log_categories = LOG_CATEGORIES,
    .reset = reset,
    .clock = clock_of,
    .check_start = check_start,
    .do_step = do_step,
};

/* ------------------------------------------------------------------------
 * Getting and setting variable values
 * --------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetReal", ANY_MODE);
    for (size_t k = 0; k < nvr; k++) {
        if (!ball_get(state_of(c), vr[k], &value[k])) {
            FAIL(c, "fmi2GetReal: no Real variable has value reference %u (valid: 0..%u)", vr[k],
                 VR_COUNT - 1);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2SetReal", ANY_MODE);
    const int before_start = c->mode == MODE_INSTANTIATED || c->mode == MODE_INITIALIZATION;
    for (size_t k = 0; k < nvr; k++) {
        const fmi2ValueReference r = vr[k];
        if (r >= VR_COUNT) {
            FAIL(c, "fmi2SetReal: no Real variable has value reference %u (valid: 0..%u)", r,
                 VR_COUNT - 1);
        }
        if (!ball_settable(r) || !before_start) {
            FAIL(c, "fmi2SetReal: %s cannot be set in %s (the start values of h and v and the "
                    "parameters g, e, v_min, h_max, t_kick, v_kick are set before "
                    "fmi2ExitInitializationMode; the model has no inputs)",
                 ball_variable_name(r), mode_name(c->mode));
        }
        *ball_variable(state_of(c), r) = value[k];
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------
 * Model Exchange
 * --------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2EnterEventMode", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    c->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *eventInfo)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2NewDiscreteStates", M(MODE_EVENT));
    BallState *s = state_of(c);
    const double bounces = s->bounces;
    const BallUpdate u = ball_event_update(s);
    if (s->bounces != bounces) {
        log_message(c, fmi2OK, LOG_EVENTS, "bounce %g at t = %.17g s, rebound v = %g m/s",
                    s->bounces, s->time, s->v);
    }
    if (u.terminate) {
        log_message(c, fmi2Warning, LOG_EVENTS,
                    "the ball reached the ceiling h_max = %g m at t = %.17g s: terminating",
                    s->h_max, s->time);
    }
    /* One update settles everything: the kick and the bounce change only
     * the continuous states, nothing they change triggers another event. */
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = u.terminate ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = u.values_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = u.next_time_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = u.next_time;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2EnterContinuousTimeMode", M(MODE_EVENT));
    c->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    Instance *c = (Instance *)comp;
    (void)noSetFMUStatePriorToCurrentPoint; /* no FMU state is offered */
    REQUIRE_MODE(c, "fmi2CompletedIntegratorStep", M(MODE_CONTINUOUS));
    *enterEventMode = ball_completed_step(state_of(c)) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2SetTime", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    state_of(c)->time = time;
    return fmi2OK;
}

static fmi2Status check_size(Instance *c, const char *function, const char *what, size_t n,
                             size_t expected)
{
    if (n != expected) {
        FAIL(c, "%s: %s = %zu, but the model has %zu", function, what, n, expected);
    }
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2SetContinuousStates", M(MODE_EVENT) | M(MODE_CONTINUOUS));
    if (check_size(c, "fmi2SetContinuousStates", "nx", nx, BALL_NX) != fmi2OK) {
        return fmi2Error;
    }
    state_of(c)->h = x[0];
    state_of(c)->v = x[1];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetDerivatives",
                 M(MODE_INITIALIZATION) | M(MODE_EVENT) | M(MODE_CONTINUOUS) | M(MODE_TERMINATED));
    if (check_size(c, "fmi2GetDerivatives", "nx", nx, BALL_NX) != fmi2OK) {
        return fmi2Error;
    }
    ball_derivatives(state_of(c), derivatives);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetEventIndicators",
                 M(MODE_INITIALIZATION) | M(MODE_EVENT) | M(MODE_CONTINUOUS) | M(MODE_TERMINATED));
    if (check_size(c, "fmi2GetEventIndicators", "ni", ni, BALL_NZ) != fmi2OK) {
        return fmi2Error;
    }
    ball_indicators(state_of(c), eventIndicators);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetContinuousStates", ANY_MODE);
    if (check_size(c, "fmi2GetContinuousStates", "nx", nx, BALL_NX) != fmi2OK) {
        return fmi2Error;
    }
    x[0] = state_of(c)->h;
    x[1] = state_of(c)->v;
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx)
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetNominalsOfContinuousStates", ANY_MODE);
    if (check_size(c, "fmi2GetNominalsOfContinuousStates", "nx", nx, BALL_NX) != fmi2OK) {
        return fmi2Error;
    }
    x_nominal[0] = 1.0;
    x_nominal[1] = 1.0;
    return fmi2OK;
}
