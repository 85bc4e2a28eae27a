/*
 * FMI 2.0 model exchange, for the FMUs with continuous states.
 *
 * pythonfmu's binary knows co-simulation only; a model-exchange instance is
 * one of its co-simulation instances, initialized as usual, that is never
 * stepped.  The slave declares its continuous states and their derivatives
 * in its fast table (nx, x0, dx0, nominal in fast_layout.h; fmus/slave.py):
 * the states are v[x0 .. x0+nx-1], their derivatives der(x) the variables
 * v[dx0 .. dx0+nx-1].  So the time and the states are set and read here, in
 * the slave's arrays, in every state the call is allowed in; the derivatives
 * come from the compiled right-hand side (the table's rhs kernel, the one
 * the co-simulation steppers integrate) while the fast path serves the
 * instance, else from fmi2GetReal of der(x), which the slave computes in
 * Python and which reports a non-finite state or input.  The model has no
 * events: no event indicators, no time events, no need of
 * fmi2CompletedIntegratorStep (numberOfEventIndicators = 0,
 * completedIntegratorStepNotNeeded = true); Event Mode only passes.
 *
 * The FMI 3.0 front (fmi3.c) serves its model-exchange calls through these:
 * the fmi2 functions where FMI 3.0 allows a call in fewer states, me_nominals
 * and me_derivatives (no check of the state) where it allows it in others.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <math.h>
#include <string.h>

/* The slave's table if NX is its number of continuous states and X is not
 * NULL (for NX > 0); NULL, logged, otherwise. */
static Fast *states_table(Shim *s, const char *call, const void *x, size_t nx) {
    Fast *f = fast_table(s);
    if (!f) {
        shim_log(s, fmi2Error, "%s: the slave did not announce its value table; the call was "
                 "ignored", call);
        return NULL;
    }
    if (nx != (size_t)f->nx) {
        shim_log(s, fmi2Error, "%s: nx = %zu, but this FMU has %lld continuous states "
                 "(the states its model description declares); the call was ignored",
                 call, nx, (long long)f->nx);
        return NULL;
    }
    if (nx && !x) {
        shim_log(s, fmi2Error, "%s: the array of %zu values is NULL; the call was ignored", call,
                 nx);
        return NULL;
    }
    return f;
}

/* The values of the slave changed: outputs and output derivatives computed
 * on read are computed again. */
static void changed(Fast *f) {
    f->ctx[CTX_STALE] = 1.0;
    f->ctx[CTX_DSTALE] = 1.0;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENTER_ONLY("fmi2SetTime", MASK_SetTime, 1)
    Fast *f = fast_table(s);
    if (!isfinite(time) || !f) {
        shim_log(s, fmi2Error, "fmi2SetTime: time = %.17g%s; the call was ignored", time,
                 f ? " is not finite" : ": the slave did not announce its value table");
        return fmi2Error;
    }
    f->ctx[CTX_TIME] = time;
    changed(f);
    s->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENTER_ONLY("fmi2SetContinuousStates", MASK_SetContinuousStates, 1)
    Fast *f = states_table(s, "fmi2SetContinuousStates", x, nx);
    if (!f) return fmi2Error;
    if (nx) memcpy(f->v + f->x0, x, nx * sizeof(double));
    changed(f);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER_ONLY("fmi2GetContinuousStates", MASK_GetContinuousStates, 1)
    Fast *f = states_table(s, "fmi2GetContinuousStates", x, nx);
    if (!f) return fmi2Error;
    if (nx) memcpy(x, f->v + f->x0, nx * sizeof(double));
    return fmi2OK;
}

fmi2Status me_nominals(Shim *s, const char *call, double x[], size_t nx) {
    Fast *f = states_table(s, call, x, nx);
    if (!f) return fmi2Error;
    if (nx) memcpy(x, f->nominal, nx * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER_ONLY("fmi2GetNominalsOfContinuousStates", MASK_GetNominalsOfContinuousStates, 1)
    return me_nominals(s, "fmi2GetNominalsOfContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    ENTER_ONLY("fmi2GetDerivatives", MASK_GetDerivatives, 1)
    return me_derivatives(s, "fmi2GetDerivatives", dx, nx);
}

fmi2Status me_derivatives(Shim *s, const char *call, double dx[], size_t nx) {
    Fast *f = states_table(s, call, dx, nx);
    if (!f) return fmi2Error;
    if (!nx) return fmi2OK;
    Fast *fast = serving(s);
    if (fast && fast->rhs && fast->rhs(fast->ctx[CTX_TIME], 0.0, fast->table) == 0) {
        memcpy(dx, f->v + f->dx0, nx * sizeof(double));
        return fmi2OK;
    }
    /* the slave computes der(x) when it is read, and reports what is wrong */
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
    fmi2ValueReference vr[64];
    fmi2Status worst = fmi2OK;
    if (!get) return fmi2Error;
    for (size_t k = 0; k < nx; k += 64) {
        size_t n = nx - k < 64 ? nx - k : 64;
        for (size_t i = 0; i < n; i++) vr[i] = (fmi2ValueReference)(f->dx0 + (int64_t)(k + i));
        begin(s);
        fmi2Status st = end(s, get(s->inner, vr, n, dx + k));
        if (st > worst) worst = st;
        if (st > fmi2Warning) break;
    }
    return worst;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) {
    ENTER_ONLY("fmi2GetEventIndicators", MASK_GetEventIndicators, 1)
    (void)z;
    if (ni != 0) {
        shim_log(s, fmi2Error, "fmi2GetEventIndicators: ni = %zu, but this FMU has no event "
                 "indicators (numberOfEventIndicators = 0); the call was ignored", ni);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER_ONLY("fmi2EnterEventMode", MASK_EnterEventMode, 1)
    s->state = EVENT_MODE;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ENTER_ONLY("fmi2NewDiscreteStates", MASK_NewDiscreteStates, 1)
    if (!info) {
        shim_log(s, fmi2Error, "fmi2NewDiscreteStates: the fmi2EventInfo pointer is NULL; the "
                 "call was ignored");
        return fmi2Error;
    }
    /* no discrete states, no time events: the iteration ends at once */
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENTER_ONLY("fmi2EnterContinuousTimeMode", MASK_EnterContinuousTimeMode, 1)
    s->state = CONTINUOUS_TIME_MODE;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    ENTER_ONLY("fmi2CompletedIntegratorStep", MASK_CompletedIntegratorStep, 1)
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation) {
        shim_log(s, fmi2Error, "fmi2CompletedIntegratorStep: enterEventMode or "
                 "terminateSimulation is NULL; the call was ignored");
        return fmi2Error;
    }
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}
