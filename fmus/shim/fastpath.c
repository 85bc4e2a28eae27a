/*
 * Calls served from the slave's arrays without Python.
 *
 * The slave keeps its Real variables in one array and names compiled kernels
 * for its step, its outputs and its output derivatives (fmus/fastpath.py): it
 * hands this shim their table (Fast, fast_layout.h) in a log message of
 * category "fastpath" (kept by shim_logger, never forwarded).  In
 * stepComplete (model exchange: eventMode, continuousTimeMode) and while the
 * slave allows it (initialized, not in error),
 * logging on or off (a call the fast path serves is one that succeeds, of
 * which the slaves log nothing; hosts such as libcosim instantiate with
 * logging on), fmi2GetReal, fmi2SetReal and fmi2DoStep are then served here
 * without entering Python; a call the fast path cannot serve (an unknown
 * value reference, a kernel that declines, a variable that is not an input)
 * goes to the slave, which reports it.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <string.h>

/* The slave's fast table, asking for it once (an empty fmi2GetReal makes the
 * slave announce it); NULL if there is none. */
Fast *fast_table(Shim *s) {
    if (!s->fast && !s->asked) {
        fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
        fmi2ValueReference vr = 0;
        fmi2Real value = 0.0;
        s->asked = 1;
        if (get && s->state != FATAL) {
            fmi2Status worst = s->worst;
            get(s->inner, &vr, 0, &value);
            s->worst = worst;
        }
    }
    return s->fast;
}

/* The fast table if this call may be served by it. */
Fast *serving(Shim *s) {
    Fast *f;
    if (!(s->state & (STEP_COMPLETE | EVENT_MODE | CONTINUOUS_TIME_MODE))) return NULL;
    f = fast_table(s);
    return f && f->ctx[CTX_ENABLED] != 0.0 ? f : NULL;
}

/* Outputs of a lazy slave computed from the current values; 0 if done. */
int fast_refresh(Fast *f) {
    if (!f->lazy || f->ctx[CTX_STALE] == 0.0) return 0;
    if (!f->refresh || f->refresh(f->ctx[CTX_TIME], 0.0, f->table) != 0) return 1;
    f->ctx[CTX_STALE] = 0.0;
    return 0;
}

void forget_fast(Shim *s) {
    s->fast = NULL;
    s->asked = 0;
}

/* fmi2GetReal served from the slave's array; 0 if served. */
int fast_get_real(Shim *s, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Fast *fast = serving(s);
    size_t i;
    if (!fast || !(n == 0 || (vr && v))) return 1;
    for (i = 0; i < n; i++)
        if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & F_REAL)) return 1;
    if (fast_refresh(fast) != 0) return 1;
    const double *x = fast->v;
    for (i = 0; i < n; i++) v[i] = x[vr[i]];
    return 0;
}

/* fmi2SetReal into the slave's array (inputs and parameters); 0 if served. */
int fast_set_real(Shim *s, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Fast *fast = serving(s);
    size_t i;
    if (!fast || !(n == 0 || (vr && v))) return 1;
    for (i = 0; i < n; i++)
        if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & F_SETTABLE)) return 1;
    double *x = fast->v;
    for (i = 0; i < n; i++) x[vr[i]] = v[i];
    fast->ctx[CTX_STALE] = 1.0;
    fast->ctx[CTX_DSTALE] = 1.0;
    return 0;
}

/* fmi2DoStep by the slave's step kernel (its arguments already checked); 0 if done. */
int fast_do_step(Shim *s, fmi2Real t, fmi2Real h) {
    Fast *fast = serving(s);
    if (!(fast && fast->step && fast_refresh(fast) == 0 && fast->step(t, h, fast->table) == 0))
        return 1;
    int order = (int)fast->ctx[CTX_ORDER];
    if (order > 0) {  /* the input derivatives are used up */
        memset(fast->din, 0, (size_t)order * (size_t)fast->n * sizeof(double));
        fast->ctx[CTX_ORDER] = 0.0;
    }
    fast->ctx[CTX_TIME] = t + h;
    if (fast->lazy != LAZY_HOLD) fast->ctx[CTX_STALE] = 1.0;
    fast->ctx[CTX_DSTALE] = 1.0;
    s->time = t + h;
    return 0;
}
