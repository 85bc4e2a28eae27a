/*
 * The input and output derivatives of FMI 2.0 co-simulation
 * (fmi2SetRealInputDerivatives, fmi2GetRealOutputDerivatives), always served
 * here, from the slave's arrays (din, dout in fast_layout.h): pythonfmu has
 * no such calls.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <math.h>

/* Check the value references and orders of a derivative call against the
 * flag BIT and the highest order MAX; 0 if all are valid. */
static int check_derivatives(Shim *s, const char *call, Fast *fast, const fmi2ValueReference vr[],
                             size_t n, const fmi2Integer order[], int bit, int64_t max) {
    if (n && (!vr || !order)) {
        shim_log(s, fmi2Error, "%s: NULL value references or orders; nothing was done", call);
        return 1;
    }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (fmi2ValueReference)fast->n || !(fast->flags[vr[i]] & bit)) {
            shim_log(s, fmi2Error, "%s: value reference %u is not %s; nothing was done", call,
                     (unsigned)vr[i], bit == F_DER_IN ? "an input that interpolates derivatives"
                     : "an output whose derivatives this FMU serves");
            return 1;
        }
        if (order[i] < 1 || order[i] > max) {
            shim_log(s, fmi2Error, "%s: order %d of value reference %u: this FMU %s orders 1..%d; "
                     "nothing was done", call, (int)order[i], (unsigned)vr[i],
                     bit == F_DER_IN ? "interpolates" : "serves", (int)max);
            return 1;
        }
    }
    return 0;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    ENTER_ONLY("fmi2SetRealInputDerivatives", MASK_SetRealInputDerivatives, 0)
    Fast *fast = fast_table(s);
    if (!fast || fast->in_order < 1) {
        shim_log(s, fmi2Error, "fmi2SetRealInputDerivatives: this FMU does not interpolate its "
                 "inputs (canInterpolateInputs = false); nothing was done");
        return fmi2Error;
    }
    if (check_derivatives(s, "fmi2SetRealInputDerivatives", fast, vr, n, order, F_DER_IN,
                          fast->in_order))
        return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            shim_log(s, fmi2Error, "fmi2SetRealInputDerivatives: derivative of order %d of "
                     "value reference %u is %g, not finite; nothing was done", (int)order[i],
                     (unsigned)vr[i], v[i]);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < n; i++) {
        fast->din[(order[i] - 1) * fast->n + vr[i]] = v[i];
        if (order[i] > fast->ctx[CTX_ORDER]) fast->ctx[CTX_ORDER] = order[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    ENTER_ONLY("fmi2GetRealOutputDerivatives", MASK_GetRealOutputDerivatives, 0)
    Fast *fast = fast_table(s);
    if (!fast || fast->out_order < 1) {
        shim_log(s, fmi2Error, "fmi2GetRealOutputDerivatives: this FMU serves no output "
                 "derivatives (maxOutputDerivativeOrder = 0); nothing was read");
        return fmi2Error;
    }
    if (check_derivatives(s, "fmi2GetRealOutputDerivatives", fast, vr, n, order, F_DER_OUT,
                          fast->out_order))
        return fmi2Error;
    if (n == 0) return fmi2OK;
    if (!v) return fmi2Error;
    if (fast->ctx[CTX_DSTALE] != 0.0) {
        Fast *fast_call = serving(s);
        if (fast_call && fast->derivatives &&
            fast->derivatives(fast->ctx[CTX_TIME], 0.0, fast->table) == 0) {
            fast->ctx[CTX_DSTALE] = 0.0;
        } else {  /* the slave computes them when its outputs are read */
            fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
            fmi2Status st;
            if (!get) return fmi2Error;
            begin(s);
            st = end(s, get(s->inner, vr, 1, v));
            if (st > fmi2Warning) return st;
        }
    }
    for (size_t i = 0; i < n; i++) v[i] = fast->dout[(order[i] - 1) * fast->n + vr[i]];
    return fmi2OK;
}
