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

#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void *inner_lib = NULL;
static char inner_error[4096] = "";

static void release_interpreter_state(void) {
    void (*finalize)(void) = (void (*)(void))dlsym(inner_lib, "finalizePythonInterpreter");
    if (finalize) finalize();
}

void *load_inner(void) {
    Dl_info info;
    char path[4096];
    void *lib, *self;
    if (inner_lib) return inner_lib;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) return NULL;
    size_t n = strlen(info.dli_fname);
    if (n < 3 || n + 16 > sizeof(path)) return NULL;
    memcpy(path, info.dli_fname, n - 3);               /* strip ".so" */
    strcpy(path + n - 3, ".pythonfmu.so");
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        const char *why = dlerror();
        snprintf(inner_error, sizeof(inner_error), "%s", why ? why : path);
        return NULL;
    }
    self = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    inner_lib = lib;
    if (self && dlsym(lib, "finalizePythonInterpreter")) atexit(release_interpreter_state);
    return inner_lib;
}

/* Why the inner binary could not be loaded (the dlopen error). */
const char *load_error(void) { return inner_error; }

void *sym(const char *name) {
    void *lib = load_inner();
    return lib ? dlsym(lib, name) : NULL;
}

/* The folder this FMU was extracted to (binaries/linux64/<model>.so is three
 * levels below it) in PATH; 0 if found. */
int fmu_folder(char *path, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&fmu_folder, &info) || !info.dli_fname) return 1;
    if (strlen(info.dli_fname) >= size) return 1;
    strcpy(path, info.dli_fname);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(path, '/');
        if (!slash) return 1;
        *slash = '\0';
    }
    return 0;
}

/* The GUID in this FMU's modelDescription.xml, or NULL if it cannot be read. */
char *model_guid(void) {
    char path[4096], buf[4096];
    if (fmu_folder(path, sizeof(path) - 32)) return NULL;
    strcat(path, "/modelDescription.xml");
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t got = fread(buf, 1, sizeof(buf) - 1, f);
    fclose(f);
    buf[got] = '\0';
    char *start = strstr(buf, " guid=\"");
    if (!start) return NULL;
    start += 7;
    char *end = strchr(start, '"');
    if (!end) return NULL;
    *end = '\0';
    return strdup(start);
}
