/*
 * The master's integrator for a model-exchange FMU in the compiled loop:
 * me_do_step() has the calling shape of fmi2DoStep, so the loop's step op
 * calls it as it calls a co-simulation FMU (cosim/master/native/me.py sets
 * up the stepper and puts its address where the FMU's instance would be).
 *
 * It is cosim/fmi/fmi2.py `FMI2ModelExchange.step` written in C, call for
 * call and rounding for rounding (compiled with -ffp-contract=off), so the
 * FMU sees the same calls with the same arguments and the states come out
 * bit for bit the same as from the Python loop:
 *
 *   - the stepper of the tableau (A, B, C) of the shared numerics
 *     (numerics/integrators.py `rk_step`), `substeps` equal integrator
 *     steps per communication step, inputs held;
 *   - a state event (an event indicator changing domain, `crossed`) located
 *     by the Illinois regula falsi of cosim/fmi/events.py `locate_crossing`
 *     on the step re-integrated to each candidate instant;
 *   - a time event (the FMU's nextEventTime) ending the step there;
 *   - a step event (fmi2CompletedIntegratorStep asking for Event Mode);
 *   - the event iteration in Event Mode, the states read back when their
 *     values changed, the indicators' domains taken anew.
 *
 * The stepper shares its arrays with the Python component (the states
 * `x`, the domains `z_ref`, the stage storage `K` ...), so either loop can
 * take over where the other stopped.  A failure is returned as fmi2Error
 * with what failed in the stepper (`failure`, `function`, `status`, the
 * instants); Python raises the error the Python loop would raise.
 */
#include <float.h>
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

enum { ME_OK = 0, ME_WARNING = 1, ME_ERROR = 3 };

/* why me_do_step() failed (me.py FAILURES) */
enum me_failure {
    ME_NONE, ME_CALL, ME_TERMINATE, ME_NON_FINITE, ME_CHATTER, ME_NO_CONVERGENCE,
};

/* the FMI functions of the failures ME_CALL names (me.py FUNCTIONS) */
enum me_function {
    F_GET_DERIVATIVES, F_SET_STATES, F_GET_INDICATORS, F_ENTER_EVENT_MODE,
    F_UPDATE_DISCRETE_STATES, F_ENTER_CONTINUOUS_TIME_MODE, F_GET_CONTINUOUS_STATES,
    F_COMPLETED_INTEGRATOR_STEP,
};

/* The calls both versions share the shape of (fmi2Component and
   fmi3Instance are pointers, fmi2Real and fmi3Float64 doubles). */
typedef int set_time_t(void *c, double t);
typedef int states_t(void *c, double x[], size_t nx);
typedef int mode_call_t(void *c);
/* FMI 2.0 */
typedef struct {
    int newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
        valuesOfContinuousStatesChanged, nextEventTimeDefined;
    double nextEventTime;
} fmi2EventInfo;
typedef int fmi2NewDiscreteStates_t(void *c, fmi2EventInfo *info);
typedef int fmi2CompletedIntegratorStep_t(void *c, int noSetPrior, int *enter, int *terminate);
/* FMI 3.0 */
typedef int fmi3UpdateDiscreteStates_t(void *c, bool *needUpdate, bool *terminate,
                                       bool *nominalsChanged, bool *valuesChanged,
                                       bool *nextTimeDefined, double *nextTime);
typedef int fmi3CompletedIntegratorStep_t(void *c, bool noSetPrior, bool *enter,
                                          bool *terminate);

typedef struct {
    /* the FMU */
    int64_t fmi_version;  /* 2 or 3 */
    void *instance;
    set_time_t *set_time;
    states_t *set_states;  /* const double x[] in FMI; not written through */
    states_t *get_derivatives;
    states_t *get_indicators;
    states_t *get_states;
    mode_call_t *enter_event_mode;
    mode_call_t *enter_continuous_time_mode;
    void *update_discrete_states;
    void *completed_integrator_step;
    int64_t needs_completed_step;
    /* the integrator */
    int64_t nx, nz, n_stages, substeps;
    const double *A, *B, *C;  /* n_stages x n_stages, row-major */
    int64_t max_events_per_step, max_event_iterations, max_locate_iterations;
    double time_tolerance_eps;
    /* the component's arrays */
    double *x, *dx, *K, *y, *y_new, *y_try, *z, *z_ref, *z_lo, *z_hi, *z_c;
    /* in and out: the FMU's time and its next time event */
    double time;
    int64_t next_event_defined;
    double next_event_time;
    /* out: what failed */
    int64_t failure, function, status;
    double t_failed, t_a, t_b;
} me_t;

/* Python's min() and max() of two floats (a NaN first stays) */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

static int fail_call(me_t *M, int function, int status, double t) {
    M->failure = ME_CALL;
    M->function = function;
    M->status = status;
    M->t_failed = t;
    return ME_ERROR;
}

static int fail(me_t *M, int failure, double t) {
    M->failure = failure;
    M->t_failed = t;
    return ME_ERROR;
}

/* numpy's sum of a contiguous float64 array (np.add.reduce: the first
   value, then the pairwise sum of the rest), for the finiteness check */
static double pairwise(const double *a, int64_t n) {
    if (n < 8) {
        double res = 0.0;
        for (int64_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        int64_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    int64_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise(a, n2) + pairwise(a + n2, n - n2);
}

static double np_sum(const double *a, int64_t n) {
    return n == 0 ? 0.0 : a[0] + pairwise(a + 1, n - 1);
}

/* _set_state: time and continuous states to the FMU; the worst status */
static int set_state(me_t *M, double t, const double *y) {
    for (int64_t j = 0; j < M->nx; j++)
        M->x[j] = y[j];
    const int st = M->set_time(M->instance, t);
    return st > ME_WARNING ? st : M->set_states(M->instance, M->x, (size_t)M->nx);
}

static int put_state(me_t *M, double t, const double *y) {
    const int st = set_state(M, t, y);
    return st > ME_WARNING ? fail_call(M, F_SET_STATES, st, t) : ME_OK;
}

/* _rhs: the derivatives at (t, y) into out */
static int rhs(me_t *M, double t, const double *y, double *out) {
    int st = set_state(M, t, y);
    if (st <= 1)
        st = M->get_derivatives(M->instance, M->dx, (size_t)M->nx);
    if (st > ME_WARNING)
        return fail_call(M, F_GET_DERIVATIVES, st, t);
    for (int64_t j = 0; j < M->nx; j++)
        out[j] = M->dx[j];
    return ME_OK;
}

/* rk_step: one step of size h from (t, y) into y_new, stages in K */
static int rk_step(me_t *M, double t, const double *y, double h, double *y_new) {
    const int64_t n = M->nx, s = M->n_stages;
    double *K = M->K;
    for (int64_t i = 0; i < s; i++) {
        for (int64_t j = 0; j < n; j++) {
            double acc = 0.0;
            for (int64_t m = 0; m < i; m++)
                acc += M->A[i * s + m] * K[m * n + j];
            y_new[j] = y[j] + h * acc;
        }
        if (rhs(M, t + M->C[i] * h, y_new, K + i * n) != ME_OK)
            return ME_ERROR;
    }
    for (int64_t j = 0; j < n; j++) {
        double acc = 0.0;
        for (int64_t i = 0; i < s; i++)
            acc += M->B[i] * K[i * n + j];
        y_new[j] = y[j] + h * acc;
    }
    return ME_OK;
}

/* _indicators: at the FMU's current time and states, into z */
static int indicators(me_t *M, double t) {
    const int st = M->get_indicators(M->instance, M->z, (size_t)M->nz);
    return st > ME_WARNING ? fail_call(M, F_GET_INDICATORS, st, t) : ME_OK;
}

static bool crossed(const double *z_ref, const double *z, int64_t nz) {
    for (int64_t j = 0; j < nz; j++)
        if ((z_ref[j] > 0.0) != (z[j] > 0.0))
            return true;
    return false;
}

/* events.time_tolerance */
static double time_tolerance(const me_t *M, double t, double h) {
    return M->time_tolerance_eps * DBL_EPSILON * (fabs(t) + fabs(h));
}

/* _indicators_after: the indicators at t on the step from (t0, y0)
   re-integrated to t, into out */
static int indicators_after(me_t *M, double t0, const double *y0, double t, double *out) {
    if (rk_step(M, t0, y0, t - t0, M->y_try) != ME_OK || put_state(M, t, M->y_try) != ME_OK
        || indicators(M, t) != ME_OK)
        return ME_ERROR;
    for (int64_t j = 0; j < M->nz; j++)
        out[j] = M->z[j];
    return ME_OK;
}

/* events._secant on the weighted ends (np.min: a NaN wins) */
static double secant(const me_t *M, double t_lo, double w_lo, double t_hi, double w_hi) {
    double best = INFINITY;
    bool any = false;
    for (int64_t j = 0; j < M->nz; j++) {
        const double a = w_lo * M->z_lo[j], b = w_hi * M->z_hi[j];
        if ((a > 0.0) == (b > 0.0))
            continue;
        const double zero = t_hi - b * (t_hi - t_lo) / (b - a);
        if (isnan(zero))
            return zero;
        best = !any || zero < best ? zero : best;
        any = true;
    }
    return best;
}

/* events.locate_crossing from (t_lo, z_lo) to (t_hi, z_hi) (in M->z_lo,
   M->z_hi); the instant into *t_event */
static int locate_crossing(me_t *M, double t0, const double *y0, double t_lo, double t_hi,
                           double tol, double *t_event) {
    const int64_t nz = M->nz;
    double w_lo = 1.0, w_hi = 1.0;
    int moved = 0;
    double widths[3] = {t_hi - t_lo, INFINITY, INFINITY};
    for (int64_t it = 0; it < M->max_locate_iterations; it++) {
        if (t_hi - t_lo <= tol)
            break;
        double t_c;
        if (widths[0] > 0.5 * widths[2])
            t_c = 0.5 * (t_lo + t_hi);
        else
            t_c = secant(M, t_lo, w_lo, t_hi, w_hi);
        t_c = py_min(py_max(t_c, t_lo + 0.5 * tol), t_hi - 0.5 * tol);
        if (indicators_after(M, t0, y0, t_c, M->z_c) != ME_OK)
            return ME_ERROR;
        if (crossed(M->z_lo, M->z_c, nz)) {
            w_lo = moved > 0 ? 0.5 * w_lo : w_lo;
            t_hi = t_c;
            for (int64_t j = 0; j < nz; j++)
                M->z_hi[j] = M->z_c[j];
            w_hi = 1.0;
            moved = 1;
        } else {
            w_hi = moved < 0 ? 0.5 * w_hi : w_hi;
            t_lo = t_c;
            for (int64_t j = 0; j < nz; j++)
                M->z_lo[j] = M->z_c[j];
            w_lo = 1.0;
            moved = -1;
        }
        widths[2] = widths[1];
        widths[1] = widths[0];
        widths[0] = t_hi - t_lo;
    }
    *t_event = t_hi;
    return ME_OK;
}

/* _step_until: integrate from (t0, y) to t_end (a step of size h) in place
   on y; stop at a state event on the way (*t_event, *found) */
static int step_until(me_t *M, double t0, double *y, double t_end, double h, double tol,
                      bool *found, double *t_event) {
    double *y_new = M->y_new;
    *found = false;
    if (rk_step(M, t0, y, h, y_new) != ME_OK || put_state(M, t_end, y_new) != ME_OK)
        return ME_ERROR;
    if (M->nz) {
        if (indicators(M, t_end) != ME_OK)
            return ME_ERROR;
        if (crossed(M->z_ref, M->z, M->nz)) {
            for (int64_t j = 0; j < M->nz; j++) {
                M->z_lo[j] = M->z_ref[j];
                M->z_hi[j] = M->z[j];
            }
            if (locate_crossing(M, t0, y, t0, t_end, tol, t_event) != ME_OK)
                return ME_ERROR;
            *found = true;
            if (*t_event < t_end && rk_step(M, t0, y, *t_event - t0, y_new) != ME_OK)
                return ME_ERROR;
            if (put_state(M, *t_event, y_new) != ME_OK)  /* the root finder left a trial state */
                return ME_ERROR;
        } else {
            for (int64_t j = 0; j < M->nz; j++)
                M->z_ref[j] = M->z[j];
        }
    }
    for (int64_t j = 0; j < M->nx; j++)
        y[j] = y_new[j];
    return ME_OK;
}

/* one call of fmi2NewDiscreteStates / fmi3UpdateDiscreteStates */
static int update_discrete_states(me_t *M, bool *needed, bool *terminate, bool *changed,
                                  bool *defined, double *next) {
    int st;
    if (M->fmi_version == 3) {
        bool nominals = false;
        st = ((fmi3UpdateDiscreteStates_t *)M->update_discrete_states)(
            M->instance, needed, terminate, &nominals, changed, defined, next);
    } else {
        fmi2EventInfo info = {0, 0, 0, 0, 0, 0.0};
        st = ((fmi2NewDiscreteStates_t *)M->update_discrete_states)(M->instance, &info);
        *needed = info.newDiscreteStatesNeeded != 0;
        *terminate = info.terminateSimulation != 0;
        *changed = info.valuesOfContinuousStatesChanged != 0;
        *defined = info.nextEventTimeDefined != 0;
        *next = info.nextEventTime;
    }
    return st;
}

/* _event_iteration: whether the values of the continuous states changed */
static int event_iteration(me_t *M, double t, bool *changed) {
    *changed = false;
    for (int64_t i = 0; i < M->max_event_iterations; i++) {
        bool needed = false, terminate = false, values = false, defined = false;
        double next = 0.0;
        const int st = update_discrete_states(M, &needed, &terminate, &values, &defined, &next);
        if (st > ME_WARNING)
            return fail_call(M, F_UPDATE_DISCRETE_STATES, st, t);
        if (terminate)
            return fail(M, ME_TERMINATE, t);
        *changed = *changed || values;
        if (!needed) {
            M->next_event_defined = defined;
            M->next_event_time = defined ? next : 0.0;
            return ME_OK;
        }
    }
    return fail(M, ME_NO_CONVERGENCE, t);
}

/* _handle_event: Event Mode at t, back with the states in y */
static int handle_event(me_t *M, double t, double *y) {
    int st = M->enter_event_mode(M->instance);
    if (st > ME_WARNING)
        return fail_call(M, F_ENTER_EVENT_MODE, st, t);
    bool changed;
    if (event_iteration(M, t, &changed) != ME_OK)
        return ME_ERROR;
    st = M->enter_continuous_time_mode(M->instance);
    if (st > ME_WARNING)
        return fail_call(M, F_ENTER_CONTINUOUS_TIME_MODE, st, t);
    if (changed) {
        st = M->get_states(M->instance, M->x, (size_t)M->nx);
        if (st > ME_WARNING)
            return fail_call(M, F_GET_CONTINUOUS_STATES, st, t);
        for (int64_t j = 0; j < M->nx; j++)
            y[j] = M->x[j];
    }
    if (M->nz) {
        if (indicators(M, t) != ME_OK)
            return ME_ERROR;
        for (int64_t j = 0; j < M->nz; j++)
            M->z_ref[j] = M->z[j];
    }
    return ME_OK;
}

/* _completed_step: whether the FMU asks for Event Mode (*enter) */
static int completed_step(me_t *M, double t, bool *enter) {
    *enter = false;
    if (!M->needs_completed_step)
        return ME_OK;
    int st;
    bool terminate;
    if (M->fmi_version == 3) {
        st = ((fmi3CompletedIntegratorStep_t *)M->completed_integrator_step)(
            M->instance, true, enter, &terminate);
    } else {
        int e = 0, x = 0;
        st = ((fmi2CompletedIntegratorStep_t *)M->completed_integrator_step)(M->instance, 1, &e,
                                                                              &x);
        *enter = e != 0;
        terminate = x != 0;
    }
    if (st > ME_WARNING)
        return fail_call(M, F_COMPLETED_INTEGRATOR_STEP, st, t);
    return terminate ? fail(M, ME_TERMINATE, t) : ME_OK;
}

/* _segment_end: where the integration from t0 towards t_b stops */
static double segment_end(const me_t *M, double t0, double t_b, double tol, bool *event) {
    const double t_next = M->next_event_time;
    if (!M->next_event_defined || t_next >= t_b + tol) {
        *event = false;
        return t_b;
    }
    *event = true;
    if (t_next <= t0 + tol)
        return t0;
    return t_next < t_b - tol ? t_next : t_b;
}

/* _advance: one integrator step of size hs from (t_a, y) to t_b, cut at
   every event on the way */
static int advance(me_t *M, double t_a, double t_b, double hs, double *y) {
    const double tol = time_tolerance(M, t_b, hs);
    double t0 = t_a;
    int64_t events = 0;
    while (t0 < t_b) {
        bool event;
        double t_end = segment_end(M, t0, t_b, tol, &event);
        if (t_end > t0) {
            const double h = t0 == t_a && t_end == t_b ? hs : t_end - t0;
            bool found, enter;
            double t_state;
            if (step_until(M, t0, y, t_end, h, tol, &found, &t_state) != ME_OK)
                return ME_ERROR;
            if (found) {
                t_end = t_state;
                event = true;
            }
            if (completed_step(M, t_end, &enter) != ME_OK)
                return ME_ERROR;
            event = enter || event;
        }
        if (event) {
            events += 1;
            if (events > M->max_events_per_step) {
                M->t_a = t_a;
                M->t_b = t_b;
                return fail(M, ME_CHATTER, t_end);
            }
            if (handle_event(M, t_end, y) != ME_OK)
                return ME_ERROR;
        }
        t0 = t_end;
    }
    return ME_OK;
}

/* FMI2ModelExchange.step from t over h, in the shape of fmi2DoStep */
int me_do_step(void *stepper, double t, double h, int no_set_prior) {
    me_t *M = stepper;
    (void)no_set_prior;
    double *y = M->y;
    M->failure = ME_NONE;
    for (int64_t j = 0; j < M->nx; j++)
        y[j] = M->x[j];
    const double hs = h / (double)M->substeps;
    if (M->nz || M->next_event_defined || M->needs_completed_step) {
        for (int64_t k = 0; k < M->substeps; k++) {
            const double t_b = k == M->substeps - 1 ? t + h : t + (double)(k + 1) * hs;
            if (advance(M, t + (double)k * hs, t_b, hs, y) != ME_OK)
                return ME_ERROR;
        }
    } else {
        for (int64_t k = 0; k < M->substeps; k++) {
            if (rk_step(M, t + (double)k * hs, y, hs, M->y_new) != ME_OK)
                return ME_ERROR;
            for (int64_t j = 0; j < M->nx; j++)
                y[j] = M->y_new[j];
        }
        if (put_state(M, t + h, y) != ME_OK)
            return ME_ERROR;
    }
    if (!isfinite(np_sum(y, M->nx)))
        return fail(M, ME_NON_FINITE, t + h);
    M->time = t + h;
    return ME_OK;
}

/* The offsets of me_t's fields in their order, and its size last, for the
   check of me.py's ctypes layout against this one */
#define FIELDS(X) X(fmi_version) X(instance) X(set_time) X(set_states) X(get_derivatives)    \
    X(get_indicators) X(get_states) X(enter_event_mode) X(enter_continuous_time_mode)        \
    X(update_discrete_states) X(completed_integrator_step) X(needs_completed_step) X(nx)     \
    X(nz) X(n_stages) X(substeps) X(A) X(B) X(C) X(max_events_per_step)                     \
    X(max_event_iterations) X(max_locate_iterations) X(time_tolerance_eps) X(x) X(dx) X(K)   \
    X(y) X(y_new) X(y_try) X(z) X(z_ref) X(z_lo) X(z_hi) X(z_c) X(time)         \
    X(next_event_defined) X(next_event_time) X(failure) X(function) X(status) X(t_failed)  \
    X(t_a) X(t_b)
#define OFFSET(f) offsetof(me_t, f),
static const int64_t LAYOUT[] = {FIELDS(OFFSET) sizeof(me_t)};

int64_t me_layout(int64_t *out, int64_t n) {
    const int64_t count = (int64_t)(sizeof LAYOUT / sizeof LAYOUT[0]);
    for (int64_t i = 0; i < n && i < count; i++)
        out[i] = LAYOUT[i];
    return count;
}
