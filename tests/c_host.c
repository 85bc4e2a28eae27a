/* The project's small C host: a process without Python that loads the
 * AUVPlant binary, runs it and prints its state (tests/test_fmus_export.py,
 * tests/test_host_runtime.py).
 *
 * argv: binary, GUID, resource URI, steps, step size.  It instantiates
 * (logging off), initializes, sets tau[3] = 80 N, takes the steps, prints
 * r, quat and nu (17 digits a line), terminates, frees and prints "freed".
 * Exit codes: 1 dlopen failed, 2 a function is missing, 3 a call did not
 * return fmi2OK, 4 fmi2Instantiate returned NULL (its log is on stderr). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) {
    va_list ap; va_start(ap, m); fprintf(stderr, "[%d] ", s); vfprintf(stderr, m, ap);
    fprintf(stderr, "\n"); va_end(ap);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }
#define CHECK(call) if ((call) != fmi2OK) { fprintf(stderr, "%s failed\n", #call); return 3; }

int main(int argc, char **argv) {
    /* argv: binary, guid, resource URI, steps, step size */
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 1; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2SetReal)
    LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("chost", fmi2CoSimulation, argv[2], argv[3], &cb,
                                      fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 4; }
    int n = atoi(argv[4]);
    double h = atof(argv[5]);
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2ExitInitializationMode(c))
    fmi2ValueReference tau3 = 2;  /* tau[3]: a constant heave force */
    fmi2Real f = 80.0;
    CHECK(fmi2SetReal(c, &tau3, 1, &f))
    for (int k = 0; k < n; k++) CHECK(fmi2DoStep(c, k * h, h, fmi2True))
    fmi2ValueReference vr[13];
    fmi2Real y[13];
    for (int i = 0; i < 13; i++) vr[i] = 12 + i;  /* r, quat, nu */
    CHECK(fmi2GetReal(c, vr, 13, y))
    for (int i = 0; i < 13; i++) printf("%.17g\n", y[i]);
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    printf("freed\n");
    fflush(stdout);
    return 0;
}
