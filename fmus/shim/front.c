/*
 * The FMI 2.0 front: every call checked against the state machine (shim.h),
 * then served by the fast path or forwarded to pythonfmu's binary.  The calls
 * of model exchange alone are in me.c.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <math.h>

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    ENTER("fmi2SetDebugLogging", MASK_SetDebugLogging)
    (void)n; (void)categories;
    s->logging = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) {
    ENTER("fmi2SetupExperiment", MASK_SetupExperiment)
    INNER(fmi2SetupExperiment)
    if (!isfinite(t0) || (stopDef && !(stop >= t0))) {
        shim_log(s, fmi2Error, "fmi2SetupExperiment: startTime = %.17g, stopTime = %.17g: "
                 "the start time must be finite and the stop time (if defined) not before it; "
                 "the call was ignored", t0, stop);
        return fmi2Error;
    }
    begin(s);
    fmi2Status st = end(s, f(s->inner, tolDef, tol, t0, stopDef, stop));
    if (st <= fmi2Warning) s->time = t0;
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", MASK_EnterInitializationMode)
    INNER(fmi2EnterInitializationMode)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning && s->state == INSTANTIATED) s->state = INITIALIZATION_MODE;
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER("fmi2ExitInitializationMode", MASK_ExitInitializationMode)
    INNER(fmi2ExitInitializationMode)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (s->state == INITIALIZATION_MODE)  /* model exchange: initialization ends in Event Mode */
        s->state = st > fmi2Warning ? ERROR : s->me ? EVENT_MODE : STEP_COMPLETE;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", MASK_Terminate)
    INNER(fmi2Terminate)
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning && s->state & MASK_Terminate) s->state = TERMINATED;
    return st;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", MASK_Reset)
    INNER(fmi2Reset)
    forget_fast(s);  /* the slave is made anew: its arrays go */
    begin(s);
    fmi2Status st = end(s, f(s->inner));
    if (st <= fmi2Warning) {
        s->state = INSTANTIATED;
        s->time = 0.0;
    }
    return st;
}

/* Forward FN(c, ARGS...) in the states MASK, escalating its status. */
#define FORWARD(FN, MASK, PARAMS, ARGS)                                         \
    fmi2Status FN PARAMS {                                                     \
        ENTER(#FN, MASK)                                                       \
        INNER(FN)                                                              \
        begin(s);                                                              \
        return end(s, f ARGS);                                                 \
    }

FORWARD(fmi2GetInteger, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetBoolean, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetString, MASK_Get,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetInteger, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetBoolean, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2SetString, MASK_Set,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (s->inner, vr, n, v))
FORWARD(fmi2GetDirectionalDerivative, MASK_GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (s->inner, u, nu, z, nz, dv, dz))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    ENTER("fmi2GetReal", MASK_Get)
    INNER(fmi2GetReal)
    if (fast_get_real(s, vr, n, v) == 0) return fmi2OK;
    begin(s);
    return end(s, f(s->inner, vr, n, v));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    ENTER("fmi2SetReal", MASK_SetReal)
    INNER(fmi2SetReal)
    if (fast_set_real(s, vr, n, v) == 0) return fmi2OK;
    begin(s);
    return end(s, f(s->inner, vr, n, v));
}

/* FORWARD of a call of co-simulation only. */
#define FORWARD_CS(FN, MASK, PARAMS, ARGS)                                      \
    fmi2Status FN PARAMS {                                                     \
        ENTER_ONLY(#FN, MASK, 0)                                               \
        INNER(FN)                                                              \
        begin(s);                                                              \
        return end(s, f ARGS);                                                 \
    }

FORWARD_CS(fmi2CancelStep, MASK_CancelStep, (fmi2Component c), (s->inner))
FORWARD_CS(fmi2GetStatus, MASK_GetStatus,
           (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (s->inner, k, v))
FORWARD_CS(fmi2GetRealStatus, MASK_GetStatus,
           (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (s->inner, k, v))
FORWARD_CS(fmi2GetIntegerStatus, MASK_GetStatus,
           (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (s->inner, k, v))
FORWARD_CS(fmi2GetBooleanStatus, MASK_GetStatus,
           (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (s->inner, k, v))
FORWARD_CS(fmi2GetStringStatus, MASK_GetStatus,
           (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (s->inner, k, v))

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    ENTER_ONLY("fmi2DoStep", MASK_DoStep, 0)
    INNER(fmi2DoStep)
    double tol = 1e-9 * fmax(1.0, fabs(s->time));
    if (!(h > 0.0) || !isfinite(h)) {
        shim_log(s, fmi2Error, "fmi2DoStep: communicationStepSize = %.17g at t = %.17g s: it must "
                 "be > 0 and finite; the step was not taken", h, s->time);
        return fmi2Error;
    }
    if (!(fabs(t - s->time) <= tol)) {
        shim_log(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s is not this "
                 "FMU's time %.17g s (the start time, then the end of the last step); the step "
                 "was not taken", t, s->time);
        return fmi2Error;
    }
    if (fast_do_step(s, t, h) == 0) return fmi2OK;
    begin(s);
    fmi2Status st = end(s, f(s->inner, t, h, noSetPrior));
    if (s->state == STEP_COMPLETE) {
        if (st <= fmi2Warning) s->time = t + h;
        else if (st == fmi2Discard) s->state = STEP_FAILED;
    }
    return st;
}

