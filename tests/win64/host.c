/*
 * A Windows FMI 2.0 host for tests/test_win64_shim.py, run under wine:
 * `host.exe <binaries\win64\Model.dll> <GUID>` loads the status shim with
 * LoadLibrary, drives it through the call sequence, derivative and state
 * checks, and prints one line a call ("<label> <status> [value]") and one a
 * log message ("LOG <status> <category> <message>"), which the test reads.
 * "sequence" runs all of it; "instantiate" only tries fmi2Instantiate.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <windows.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st,
                   fmi2String category, fmi2String message, ...) {
    char text[16384];
    va_list ap;
    (void)env; (void)name;
    va_start(ap, message);
    vsnprintf(text, sizeof(text), message, ap);
    va_end(ap);
    for (char *p = text; *p; p++)
        if (*p == '\n' || *p == '\r') *p = '|';
    printf("LOG %d %s %s\n", (int)st, category, text);
}

static HMODULE lib;
#define F(NAME) ((NAME##TYPE *)(void *)GetProcAddress(lib, #NAME))
#define SHOW(LABEL, EXPR) printf("%s %d\n", LABEL, (int)(EXPR))
#define SHOWV(LABEL, EXPR, V) do { int st_ = (int)(EXPR); printf("%s %d %.17g\n", LABEL, st_, V); } while (0)

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IONBF, 0);
    if (argc < 4) return 2;
    lib = LoadLibraryA(argv[1]);
    if (!lib) {
        printf("loadlibrary failed %lu\n", GetLastError());
        return 3;
    }
    const char *guid = argv[2];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2ValueReference u = 0, y = 1, k = 2, odd = 99;
    fmi2Integer one = 1, four = 4, two = 2;
    fmi2Real x = 0.0, half = 0.5, inf = 1.0 / 0.0;

    printf("version %s %s\n", F(fmi2GetVersion)(), F(fmi2GetTypesPlatform)());
    printf("exports");
    const char *names[] = {"fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
                           "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
                           "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", NULL};
    for (int i = 0; names[i]; i++) printf(" %d", GetProcAddress(lib, names[i]) != NULL);
    printf("\n");
    c = F(fmi2Instantiate)("m", fmi2CoSimulation, guid, "file:///C:/fmu/resources", &cb,
                           fmi2False, fmi2False);
    printf("instantiate %s\n", c ? "ok" : "NULL");
    if (!c || strcmp(argv[3], "sequence") != 0) return c ? 0 : 1;

    HMODULE py = GetModuleHandleA("python3.dll");
    int (*interrupts)(void) = py ? (int (*)(void))(void *)GetProcAddress(py, "standin_interrupts")
                                 : NULL;
    printf("wrongguid %s\n", F(fmi2Instantiate)("w", fmi2CoSimulation, "{not-it}", "", &cb,
                                                fmi2False, fmi2False) ? "ok" : "NULL");
    printf("modelexchange %s\n", F(fmi2Instantiate)("me", fmi2ModelExchange, guid, "", &cb,
                                                    fmi2False, fmi2False) ? "ok" : "NULL");
    SHOW("step_before_init", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
    SHOW("outder_before_init", F(fmi2GetRealOutputDerivatives)(c, &y, 1, &one, &x));
    SHOW("exit_before_enter", F(fmi2ExitInitializationMode)(c));
    SHOW("setup", F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    SHOW("enter", F(fmi2EnterInitializationMode)(c));
    fmi2Real u0 = 1.5;
    SHOW("set_u", F(fmi2SetReal)(c, &u, 1, &u0));
    SHOW("exit", F(fmi2ExitInitializationMode)(c));
    SHOW("setup_after_init", F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    SHOW("step_h_-1", F(fmi2DoStep)(c, 0.0, -1.0, fmi2True));
    SHOW("step_h_0", F(fmi2DoStep)(c, 0.0, 0.0, fmi2True));
    SHOW("step_wrong_time", F(fmi2DoStep)(c, 0.5, 0.1, fmi2True));
    SHOW("step_1", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
    SHOWV("get_y", F(fmi2GetReal)(c, &y, 1, &x), x);
    SHOW("inder_order_4", F(fmi2SetRealInputDerivatives)(c, &u, 1, &four, &half));
    SHOW("inder_of_output", F(fmi2SetRealInputDerivatives)(c, &y, 1, &one, &half));
    SHOW("inder_inf", F(fmi2SetRealInputDerivatives)(c, &u, 1, &one, &inf));
    SHOW("inder_1", F(fmi2SetRealInputDerivatives)(c, &u, 1, &one, &half));
    x = -1.0;
    SHOWV("outder_1", F(fmi2GetRealOutputDerivatives)(c, &y, 1, &one, &x), x);
    x = -1.0;
    SHOWV("outder_2", F(fmi2GetRealOutputDerivatives)(c, &y, 1, &two, &x), x);
    SHOW("outder_of_input", F(fmi2GetRealOutputDerivatives)(c, &u, 1, &one, &x));
    SHOW("outder_order_4", F(fmi2GetRealOutputDerivatives)(c, &y, 1, &four, &x));
    SHOW("step_2", F(fmi2DoStep)(c, 0.1, 0.1, fmi2True));
    SHOWV("get_u", F(fmi2GetReal)(c, &u, 1, &x), x);
    SHOWV("outder_1_after_step", F(fmi2GetRealOutputDerivatives)(c, &y, 1, &one, &x), x);

    fmi2FMUstate s1 = NULL, s2 = NULL, copy;
    SHOW("getstate", F(fmi2GetFMUstate)(c, &s1));
    SHOW("step_3", F(fmi2DoStep)(c, 0.2, 0.1, fmi2True));
    SHOWV("get_u_3", F(fmi2GetReal)(c, &u, 1, &x), x);
    fmi2Real u9 = 9.0;
    SHOW("set_u_9", F(fmi2SetReal)(c, &u, 1, &u9));
    SHOW("setstate", F(fmi2SetFMUstate)(c, s1));
    SHOWV("get_u_restored", F(fmi2GetReal)(c, &u, 1, &x), x);
    SHOW("step_at_restored_time", F(fmi2DoStep)(c, 0.2, 0.1, fmi2True));
    size_t size = 0;
    SHOW("statesize", F(fmi2SerializedFMUstateSize)(c, s1, &size));
    printf("size %u\n", (unsigned)size);
    fmi2Byte *bytes = (fmi2Byte *)calloc(1, size);
    SHOW("serialize_small", F(fmi2SerializeFMUstate)(c, s1, bytes, size - 1));
    SHOW("serialize", F(fmi2SerializeFMUstate)(c, s1, bytes, size));
    SHOW("deserialize", F(fmi2DeSerializeFMUstate)(c, bytes, size, &s2));
    fmi2Real u7 = 7.0;
    SHOW("set_u_7", F(fmi2SetReal)(c, &u, 1, &u7));
    SHOW("setstate_deserialized", F(fmi2SetFMUstate)(c, s2));
    SHOWV("get_u_deserialized", F(fmi2GetReal)(c, &u, 1, &x), x);
    bytes[size - 1] ^= 0x55;
    fmi2FMUstate s3 = NULL;
    SHOW("deserialize_corrupted", F(fmi2DeSerializeFMUstate)(c, bytes, size, &s3));
    memset(bytes, 0, size);
    SHOW("deserialize_zeros", F(fmi2DeSerializeFMUstate)(c, bytes, size, &s3));
    fmi2FMUstate garbage = (fmi2FMUstate)bytes;
    SHOW("setstate_garbage", F(fmi2SetFMUstate)(c, garbage));
    SHOW("freestate_garbage", F(fmi2FreeFMUstate)(c, &garbage));
    copy = s1;
    SHOW("freestate", F(fmi2FreeFMUstate)(c, &s1));
    printf("freed_is_null %d\n", s1 == NULL);
    SHOW("freestate_again", F(fmi2FreeFMUstate)(c, &copy));
    SHOW("freestate_null", F(fmi2FreeFMUstate)(c, &s1));
    SHOW("freestate_2", F(fmi2FreeFMUstate)(c, &s2));

    printf("interrupts_before %d\n", interrupts ? interrupts() : -1);
    SHOW("interrupted_call", F(fmi2SetInteger)(c, &odd, 1, &one));
    printf("interrupts_after %d\n", interrupts ? interrupts() : -1);

    SHOW("terminate", F(fmi2Terminate)(c));
    SHOW("step_after_terminate", F(fmi2DoStep)(c, 0.3, 0.1, fmi2True));
    SHOWV("get_y_terminated", F(fmi2GetReal)(c, &y, 1, &x), x);
    SHOW("reset", F(fmi2Reset)(c));
    SHOW("setup_after_reset", F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    F(fmi2FreeInstance)(c);
    printf("freed 1\n");
    F(fmi2FreeInstance)(c);
    printf("freed_again 1\n");
    SHOW("step_freed", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
    fmi2Component d = F(fmi2Instantiate)("m", fmi2CoSimulation, guid, "file:///C:/fmu/resources",
                                         &cb, fmi2False, fmi2False);
    printf("reinstantiate %s\n", d ? "ok" : "NULL");
    SHOW("setup_new", F(fmi2SetupExperiment)(d, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    F(fmi2FreeInstance)(d);
    (void)k;
    printf("done\n");
    return 0;
}
