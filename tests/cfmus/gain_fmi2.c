/*
 * CGain: y = k u + c as an FMI 2.0 Co-Simulation FMU in plain C.
 *
 * The output follows the input without a step (direct feedthrough,
 * declared in ModelStructure): fmi2GetReal of y evaluates k u + c with the
 * u last set.  Two gains connected in a ring, g1.y -> g2.u and
 * g2.y -> g1.u, are the smallest algebraic loop; it has the unique solution
 *
 *     y1 = (c1 + k1 c2) / (1 - k1 k2),   y2 = k2 y1 + c2   (k1 k2 != 1),
 *
 * and fixed-point iteration converges to it if and only if |k1 k2| < 1.
 *
 * Value references (see modelDescription.xml): 0 k, 1 c, 2 u, 3 y.
 *
 * The calls that do not depend on the model are in fmi2_common.c.
 */
#include <math.h>

#include "fmi2_common.h"

/* Must equal the guid attribute of modelDescription.xml; cbuild.py checks
 * that it does before compiling. */
#define MODEL_GUID "{c4f1a8e2-5d37-4b69-8e0a-7b2d9f6c1e53}"

#define VR_K 0u
#define VR_C 1u
#define VR_U 2u
#define VR_Y 3u
#define VR_COUNT 4u

typedef struct {
    Instance fmi; /* first, see fmi2_common.h */
    double time;
    double k, c, u;
} Gain;

/* ------------------------------------------------------------------------
 * The model as the shared functions see it
 * --------------------------------------------------------------------- */

/* The start values of modelDescription.xml. */
static void reset(Instance *c)
{
    Gain *g = (Gain *)c;
    g->time = 0.0;
    g->k = 1.0;
    g->c = 0.0;
    g->u = 0.0;
}

static double *clock_of(Instance *c) { return &((Gain *)c)->time; }

static fmi2Status check_start(Instance *c)
{
    const Gain *g = (const Gain *)c;
    if (!isfinite(g->k) || !isfinite(g->c)) {
        FAIL(c, "parameters k = %g and c = %g must be finite", g->k, g->c);
    }
    return fmi2OK;
}

/* Nothing to integrate: y follows u at once, only the clock advances. */
static fmi2Status do_step(Instance *c, double t, double h)
{
    ((Gain *)c)->time = t + h;
    return fmi2OK;
}

static const char *const LOG_CATEGORIES[] = {LOG_ERROR, NULL};

const Fmi2Model FMI2_MODEL = {
    .identifier = "CGain",
    .guid = MODEL_GUID,
    .types = M(fmi2CoSimulation),
    .instance_size = sizeof(Gain),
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
    Gain *g = (Gain *)comp;
    REQUIRE_MODE(c, "fmi2GetReal", M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED));
    for (size_t i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_K: value[i] = g->k; break;
        case VR_C: value[i] = g->c; break;
        case VR_U: value[i] = g->u; break;
        case VR_Y: value[i] = g->k * g->u + g->c; break;
        default:
            FAIL(c, "fmi2GetReal: no Real variable has value reference %u (valid: 0 k, 1 c, 2 u, "
                    "3 y)", vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    Gain *g = (Gain *)comp;
    REQUIRE_MODE(c, "fmi2SetReal", M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP));
    const int before_start = c->mode != MODE_STEP;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_U) {
            g->u = value[i];
        } else if (vr[i] == VR_K && before_start) {
            g->k = value[i];
        } else if (vr[i] == VR_C && before_start) {
            g->c = value[i];
        } else if (vr[i] < VR_COUNT) {
            FAIL(c, "fmi2SetReal: value reference %u cannot be set in %s (k and c are fixed "
                    "parameters, y is an output; after initialization only u can be set)",
                 vr[i], mode_name(c->mode));
        } else {
            FAIL(c, "fmi2SetReal: no Real variable has value reference %u (valid: 0 k, 1 c, 2 u, "
                    "3 y)", vr[i]);
        }
    }
    return fmi2OK;
}

