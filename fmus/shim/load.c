/*
 * Loading pythonfmu's binary, releasing it at exit, and this FMU's GUID.
 *
 * Exit.  pythonfmu's binary releases its interpreter state from a library
 * destructor (onLibraryUnload -> finalizePythonInterpreter, `pyState =
 * nullptr`).  At exit that destructor runs in _dl_fini, after exit() has run
 * the destructor of that same static std::shared_ptr: the assignment then
 * releases the control block a second time, decrementing a counter inside
 * freed memory, and a later exit-time free (often libgfortran's, which numpy
 * and SciPy load) aborts with 'corrupted double-linked list' or 'free():
 * corrupted unsorted chunks'.  So once the inner binary is loaded the shim
 * registers an exit handler that calls finalizePythonInterpreter itself:
 * exit handlers run last-registered first, so it runs before the static
 * destructor, which then, like the library destructor, finds an empty
 * pointer.  The shim pins itself (RTLD_NODELETE) so that the handler stays
 * valid after the host unloads the FMU; the inner binary is never unloaded
 * (it holds the interpreter's state).
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void *inner_lib = NULL;
static char inner_error[4096] = "";

#ifndef _WIN32
static void release_interpreter_state(void) {
    void (*finalize)(void) = (void (*)(void))plat_sym(inner_lib, "finalizePythonInterpreter");
    if (finalize) finalize();
}
#endif

/* The path of pythonfmu's binary: this one's, ".pythonfmu" before its
 * extension (<model>.so -> <model>.pythonfmu.so, <model>.dll ->
 * <model>.pythonfmu.dll); 0 if it fits in PATH. */
static int inner_path(char *path, size_t size) {
    char self[4096];
    if (plat_self(self, sizeof(self))) return 1;
    char *dot = strrchr(self, '.');
    char *sep = strrchr(self, '/');
#ifdef _WIN32
    char *back = strrchr(self, '\\');
    if (back > sep) sep = back;
#endif
    if (!dot || (sep && dot < sep)) return 1;
    return snprintf(path, size, "%.*s.pythonfmu%s", (int)(dot - self), self, dot) >= (int)size;
}

void *load_inner(void) {
    char path[4200];
    if (inner_lib) return inner_lib;
    if (inner_path(path, sizeof(path))) {
        snprintf(inner_error, sizeof(inner_error), "cannot tell where this binary is");
        return NULL;
    }
    void *lib = plat_open(path, 0);
    if (!lib) {
        snprintf(inner_error, sizeof(inner_error), "%s", plat_open_error());
        return NULL;
    }
    inner_lib = lib;
#ifndef _WIN32  /* the double release at exit is glibc's order of exit destructors */
    if (plat_pin_self() == 0 && plat_sym(lib, "finalizePythonInterpreter"))
        atexit(release_interpreter_state);
#endif
    return inner_lib;
}

/* Why the inner binary could not be loaded (the loader's error). */
const char *load_error(void) { return inner_error; }

void *sym(const char *name) {
    void *lib = load_inner();
    return lib ? plat_sym(lib, name) : NULL;
}

/* The folder this FMU was extracted to (binaries/<platform>/<model>.<ext>
 * is three levels below it) in PATH; 0 if found. */
int fmu_folder(char *path, size_t size) {
    if (plat_self(path, size)) return 1;
    for (int up = 0; up < 3; up++) {
        char *sep = strrchr(path, '/');
#ifdef _WIN32
        char *back = strrchr(path, '\\');
        if (back > sep) sep = back;
#endif
        if (!sep) return 1;
        *sep = '\0';
    }
    return 0;
}

/* The first SIZE - 1 bytes of this FMU's modelDescription.xml into BUF (its
 * root element and first children); 0 if read. */
static int description_head(char *buf, size_t size) {
    char path[4096];
    if (fmu_folder(path, sizeof(path) - 32)) return 1;
    strcat(path, "/modelDescription.xml");
    FILE *f = fopen(path, "rb");
    if (!f) return 1;
    size_t got = fread(buf, 1, size - 1, f);
    fclose(f);
    buf[got] = '\0';
    return 0;
}

/* Whether this FMU's modelDescription.xml declares model exchange (its
 * ModelExchange element comes first, before CoSimulation): 1 or 0, -1 if it
 * cannot be read (fmpy's simulate_fmu extracts only binaries/ and
 * resources/). */
int model_exchange_declared(void) {
    char buf[4096];
    if (description_head(buf, sizeof(buf))) return -1;
    return strstr(buf, "<ModelExchange") != NULL;
}

/* The GUID in this FMU's modelDescription.xml (FMI 3.0: its instantiationToken),
 * or NULL if it cannot be read. */
char *model_guid(void) {
    char buf[4096];
    if (description_head(buf, sizeof(buf))) return NULL;
    char *start = strstr(buf, " guid=\"");
    if (start) {
        start += 7;
    } else if ((start = strstr(buf, " instantiationToken=\"")) != NULL) {
        start += 21;
    } else {
        return NULL;
    }
    char *end = strchr(start, '"');
    if (!end) return NULL;
    *end = '\0';
    return strdup(start);
}
