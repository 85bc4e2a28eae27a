/*
 * Instances: fmi2Instantiate, fmi2FreeInstance and the registry of live ones.
 * A model-exchange instance (of an FMU whose model description declares model
 * exchange) is a co-simulation instance of pythonfmu's binary: me.c serves the
 * calls of model exchange from the slave's arrays.
 *
 * The live instances are registered: a pointer that is not (a second
 * fmi2FreeInstance, a pointer the host made up) is refused instead of
 * followed.
 *
 * Reuse.  pythonfmu's fmi2Instantiate executes the slave's module again and
 * keeps what that defines (about 20 kB a time), so a process that creates and
 * frees instances in a loop would grow without bound.  A freed instance is
 * reset (fmi2Reset: a new Python object of the slave class) and kept; the
 * next fmi2Instantiate with the same instance name, resource location and
 * visibility takes it instead of a new one.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <stdlib.h>
#include <string.h>

static plat_mutex registry = PLAT_MUTEX_INIT;
static Shim *live = NULL;
static Shim *kept = NULL;  /* freed instances, reset, for reuse */
static int n_kept = 0;
#define MAX_KEPT 16

Shim *find(fmi2Component c) {
    Shim *s;
    plat_lock(&registry);
    for (s = live; s && s != (Shim *)c; s = s->next) {}
    plat_unlock(&registry);
    return s;
}

/* A kept instance for these arguments, taken from the kept ones; NULL if none. */
static Shim *take_kept(fmi2String name, fmi2String resources, fmi2Boolean visible) {
    Shim **p, *s;
    plat_lock(&registry);
    for (p = &kept; *p; p = &(*p)->next) {
        Shim *k = *p;
        if (strcmp(k->name, name) == 0 && k->visible == visible &&
            strcmp(k->resources, resources ? resources : "") == 0) break;
    }
    s = *p;
    if (s) {
        *p = s->next;
        n_kept--;
    }
    plat_unlock(&registry);
    return s;
}

/* A new instance of the inner binary's F; NULL (logged) if it fails. */
static Shim *create(fmi2InstantiateTYPE *f, fmi2String name, fmi2String guid,
                    fmi2String resources, const fmi2CallbackFunctions *functions,
                    fmi2Boolean visible) {
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (!s) return NULL;
    if (functions) s->host = *functions;  /* the inner binary may log while it starts */
    s->name = strdup(name);
    s->resources = strdup(resources ? resources : "");
    s->visible = visible;
    s->callbacks.logger = shim_logger;
    s->callbacks.componentEnvironment = s;
    if (s->name && s->resources) {
        runtime_enter();
        s->inner = f(name, fmi2CoSimulation, guid, resources, &s->callbacks, visible, fmi2True);
        runtime_leave();
    }
    if (!s->inner) {
        free(s->name);
        free(s->resources);
        free(s);
        return NULL;
    }
    return s;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    fmi2InstantiateTYPE *f;
    char *expected, report[8192];
    Shim *s;
    if (runtime_ensure(report, sizeof(report)) != 0) {
        log_direct(functions, name, "fmi2Instantiate: %s", report);
        return NULL;
    }
    f = (fmi2InstantiateTYPE *)sym("fmi2Instantiate");
    if (!f) {
        log_direct(functions, name, "fmi2Instantiate: cannot load the pythonfmu binary next "
                   "to this one: %s", load_error());
        return NULL;
    }
    if (!name || !name[0]) {
        log_direct(functions, "", "fmi2Instantiate: the instance name is empty; give each "
                   "instance a name");
        return NULL;
    }
    /* model exchange where the model description declares it; where it cannot be
     * read, the slave's table says below whether the model has states */
    if (type != fmi2CoSimulation && !(type == fmi2ModelExchange && model_exchange_declared())) {
        log_direct(functions, name, "fmi2Instantiate: this FMU is for co-simulation only "
                   "(fmuType %d requested); instantiate it as fmi2CoSimulation", (int)type);
        return NULL;
    }
    expected = model_guid();
    if (expected && (!guid || strcmp(guid, expected) != 0)) {
        log_direct(functions, name, "fmi2Instantiate: GUID '%s' is not this FMU's ('%s', "
                   "modelDescription.xml); the host read another modelDescription",
                   guid ? guid : "(null)", expected);
        free(expected);
        return NULL;
    }
    s = take_kept(name, resources, visible);
    if (!s) s = create(f, name, guid, resources, functions, visible);
    if (!s) {
        free(expected);
        return NULL;
    }
    if (functions) s->host = *functions;
    s->callbacks.allocateMemory = s->host.allocateMemory;
    s->callbacks.freeMemory = s->host.freeMemory;
    s->callbacks.stepFinished = s->host.stepFinished;
    free(s->guid);
    s->guid = expected ? expected : strdup(guid ? guid : "");
    s->logging = loggingOn;
    s->me = type == fmi2ModelExchange;
    s->state = INSTANTIATED;
    s->time = 0.0;
    plat_lock(&registry);
    s->next = live;
    live = s;
    plat_unlock(&registry);
    if (loggingOn && runtime_chosen()[0]) shim_log(s, fmi2OK, "fmi2Instantiate: %s", runtime_chosen());
    if (s->me && !(fast_table(s) && s->fast->nx > 0)) {
        log_direct(functions, name, "fmi2Instantiate: this FMU is for co-simulation only (it has "
                   "no continuous states); instantiate it as fmi2CoSimulation");
        fmi2FreeInstance(s);
        return NULL;
    }
    return s;
}

/* Free the shim's part of an instance, and the inner instance unless it
 * reported fmi2Fatal: pythonfmu has then released its Python objects already
 * and would release them again (a heap corruption); it is left allocated. */
static void destroy(Shim *s) {
    fmi2FreeInstanceTYPE *f = (fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance");
    if (f && s->state != FATAL) f(s->inner);
    free(s->name);
    free(s->guid);
    free(s->resources);
    free(s);
}

void fmi2FreeInstance(fmi2Component c) {
    fmi2ResetTYPE *reset = (fmi2ResetTYPE *)sym("fmi2Reset");
    Shim **p, *s = NULL;
    plat_lock(&registry);
    for (p = &live; *p; p = &(*p)->next) {
        if (*p == (Shim *)c) {
            s = *p;
            *p = s->next;
            break;
        }
    }
    plat_unlock(&registry);
    if (!s) return;  /* NULL, freed already, or never ours */
    free_states(s);
    if (s->state != FATAL && reset) {
        begin(s);
        forget_fast(s);
        fmi2Status st = reset(s->inner);
        s->host.logger = NULL;  /* the host's callbacks end with this instance */
        if (st == fmi2Fatal || s->worst == fmi2Fatal) s->state = FATAL;
        if (st == fmi2OK && s->worst <= fmi2Warning) {
            Shim *oldest = NULL;
            plat_lock(&registry);
            s->next = kept;
            kept = s;
            if (++n_kept > MAX_KEPT) {
                Shim **p = &kept;
                while ((*p)->next) p = &(*p)->next;
                oldest = *p;
                *p = NULL;
                n_kept--;
            }
            plat_unlock(&registry);
            if (oldest) destroy(oldest);
            return;
        }
    }
    destroy(s);
}
