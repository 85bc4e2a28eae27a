/*
 * CCounter: an FMI 2.0 Co-Simulation FMU in plain C with Integer and
 * Boolean ports, for the master's exchange of those types.
 *
 * Each step adds the Integer input `increment` to the Integer output
 * `count` when the Boolean input `enable` is true; the Boolean output
 * `odd` says whether count is odd and the Real output `level` is count / 2.
 * Two counters, c1.count -> c2.increment and c1.odd -> c2.enable, make a
 * sequence that a wrong conversion (a Boolean read as an Integer, an
 * Integer rounded through a float) changes.
 *
 * Value references, per type (see modelDescription.xml): Integer 0
 * increment, 1 count; Boolean 0 enable, 1 odd; Real 0 level.
 */
#include "fmi2_common.h"

#define MODEL_GUID "{8d3e5b71-2c64-4f0a-b9d8-61e0a7c4f2b9}"

typedef struct {
    Instance fmi; /* first, see fmi2_common.h */
    double time;
    int increment, count, enable;
} Counter;

static void reset(Instance *c)
{
    Counter *k = (Counter *)c;
    k->time = 0.0;
    k->increment = 1;
    k->count = 0;
    k->enable = 1;
}

static double *clock_of(Instance *c) { return &((Counter *)c)->time; }

static fmi2Status check_start(Instance *c)
{
    (void)c;
    return fmi2OK;
}

static fmi2Status do_step(Instance *c, double t, double h)
{
    Counter *k = (Counter *)c;
    if (k->enable) k->count += k->increment;
    k->time = t + h;
    return fmi2OK;
}

static const char *const LOG_CATEGORIES[] = {LOG_ERROR, NULL};

const Fmi2Model FMI2_MODEL = {
    .identifier = "CCounter",
    .guid = MODEL_GUID,
    .types = M(fmi2CoSimulation),
    .instance_size = sizeof(Counter),
    .log_categories = LOG_CATEGORIES,
    .reset = reset,
    .clock = clock_of,
    .check_start = check_start,
    .do_step = do_step,
};

#define READABLE (M(MODE_INITIALIZATION) | M(MODE_STEP) | M(MODE_TERMINATED))
#define WRITABLE (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_STEP))

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2GetReal", READABLE);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != 0) FAIL(c, "fmi2GetReal: no Real variable has value reference %u (0 level)",
                             vr[i]);
        value[i] = 0.5 * ((Counter *)comp)->count;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *c = (Instance *)comp;
    (void)value;
    REQUIRE_MODE(c, "fmi2SetReal", WRITABLE);
    if (nvr > 0) FAIL(c, "fmi2SetReal: value reference %u: the only Real, level, is an output",
                      vr[0]);
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    Counter *k = (Counter *)comp;
    REQUIRE_MODE(c, "fmi2GetInteger", READABLE);
    for (size_t i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case 0: value[i] = k->increment; break;
        case 1: value[i] = k->count; break;
        default: FAIL(c, "fmi2GetInteger: no Integer variable has value reference %u (0 "
                         "increment, 1 count)", vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    Instance *c = (Instance *)comp;
    Counter *k = (Counter *)comp;
    REQUIRE_MODE(c, "fmi2SetInteger", WRITABLE);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 0) {
            k->increment = value[i];
        } else if (vr[i] == 1 && c->mode != MODE_STEP) {
            k->count = value[i];  /* its start value */
        } else {
            FAIL(c, "fmi2SetInteger: value reference %u cannot be set in %s (0 increment is the "
                    "input; 1 count only its start)", vr[i], mode_name(c->mode));
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    Counter *k = (Counter *)comp;
    REQUIRE_MODE(c, "fmi2GetBoolean", READABLE);
    for (size_t i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case 0: value[i] = k->enable ? fmi2True : fmi2False; break;
        case 1: value[i] = (k->count % 2 != 0) ? fmi2True : fmi2False; break;
        default: FAIL(c, "fmi2GetBoolean: no Boolean variable has value reference %u (0 enable, "
                         "1 odd)", vr[i]);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    Instance *c = (Instance *)comp;
    REQUIRE_MODE(c, "fmi2SetBoolean", WRITABLE);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != 0) FAIL(c, "fmi2SetBoolean: value reference %u: only 0 (enable) is an input",
                             vr[i]);
        ((Counter *)comp)->enable = value[i] != fmi2False;
    }
    return fmi2OK;
}
