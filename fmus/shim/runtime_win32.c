/*
 * Finding a Python runtime on Windows (runtime.c serves on POSIX; this file
 * is empty there).
 *
 * pythonfmu's DLL links python3.dll, CPython's stable-ABI library, itself:
 * Windows loads it with the DLL, so there is no libpython to load with global
 * symbols and no home to set (CPython finds its standard library from the
 * folder of its own DLL).  What a host needs is that python3.dll can be
 * found.  Before pythonfmu's DLL is loaded the shim takes, in this order:
 *
 *   - the python3.dll already in the process (a Python host: FMPy, a Python
 *     master): nothing is changed;
 *   - if AUV2SM_PYTHON is set, the python3.dll in the folder of the
 *     interpreter it names (e.g. C:\Python312\python.exe, or a virtual
 *     environment's Scripts\python.exe, whose pyvenv.cfg home is followed),
 *     and no other;
 *   - else python3.dll on the DLL search path (the folder of a Python
 *     installation on the PATH).
 *
 * A virtual environment's packages are not on that Python's path (nothing
 * sets PYTHONPATH here: the host's C runtime may hold its own copy of the
 * environment): its base installation's are, with PYTHONPATH as the host
 * has it.  The one loaded stays in the process, so pythonfmu's DLL binds to
 * it.  Paths are the ANSI code page's (GetModuleFileNameA).  If
 * none loads, fmi2Instantiate fails with a message that says what was tried
 * and what to install or set.  Unlike runtime.c nothing is run: the Python
 * version (3.9 or newer), numpy and numba are not checked here; a Python
 * without numpy fails in the slave's first import, which pythonfmu logs.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#ifdef _WIN32

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <windows.h>

#define ENV_VAR "AUV2SM_PYTHON"
#define PY_DLL "python3.dll"

static plat_mutex lock = PLAT_MUTEX_INIT;
static int ready = 0;
static char chosen[8192] = "";

/* The folder of PATH (without its last component) in DIR. */
static void folder_of(const char *path, char *dir, size_t size) {
    snprintf(dir, size, "%s", path);
    char *sep = strrchr(dir, '\\'), *slash = strrchr(dir, '/');
    if (slash > sep) sep = slash;
    if (sep) *sep = '\0';
    else snprintf(dir, size, ".");
}

/* The home of the virtual environment whose interpreter is in DIR (its
 * pyvenv.cfg is in DIR or one level up), in HOME; 0 if there is one. */
static int venv_home(const char *dir, char *home, size_t size) {
    char up[4096], file[4200], line[4200];
    const char *where[2] = {dir, up};
    folder_of(dir, up, sizeof(up));
    for (int i = 0; i < 2; i++) {
        snprintf(file, sizeof(file), "%s\\pyvenv.cfg", where[i]);
        FILE *f = fopen(file, "r");
        if (!f) continue;
        while (fgets(line, sizeof(line), f)) {
            char *eq = strchr(line, '=');
            if (strncmp(line, "home", 4) != 0 || !eq) continue;
            eq++;
            while (*eq == ' ') eq++;
            eq[strcspn(eq, "\r\n")] = '\0';
            snprintf(home, size, "%s", eq);
            fclose(f);
            return 0;
        }
        fclose(f);
    }
    return 1;
}

/* Load python3.dll from DIR; 0 if loaded, else a line of TRIED says why. */
static int load_from(const char *dir, const char *where, char *tried, size_t size) {
    char path[4200], why[1200], module[4096] = "";
    snprintf(path, sizeof(path), "%s\\" PY_DLL, dir);
    HMODULE py = LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    if (!py) {
        plat_error_text(GetLastError(), why, sizeof(why));
        appendf(tried, size, "\n  - %s: %s does not load (%s)", where, path, why);
        return 1;
    }
    GetModuleFileNameA(py, module, sizeof(module));
    snprintf(chosen, sizeof(chosen), "Python's %s (%s)", module, where);
    return 0;
}

static int find_runtime(char *tried, size_t size) {
    char dir[4096], home[4096], why[1200], module[4096] = "";
    const char *named = getenv(ENV_VAR);
    if (named && named[0]) {
        char where[4200];
        DWORD attr = GetFileAttributesA(named);
        snprintf(where, sizeof(where), ENV_VAR "=%s", named);
        if (attr == INVALID_FILE_ATTRIBUTES || (attr & FILE_ATTRIBUTE_DIRECTORY)) {
            appendf(tried, size, "\n  - %s: no such file", where);
            return 1;
        }
        folder_of(named, dir, sizeof(dir));
        if (load_from(dir, where, tried, size) == 0) return 0;
        if (venv_home(dir, home, sizeof(home)) == 0)
            return load_from(home, "the home of that virtual environment", tried, size);
        return 1;
    }
    appendf(tried, size, "\n  - " ENV_VAR ": not set");
    HMODULE py = LoadLibraryA(PY_DLL);
    if (!py) {
        plat_error_text(GetLastError(), why, sizeof(why));
        appendf(tried, size, "\n  - " PY_DLL " on the DLL search path (the PATH): %s", why);
        return 1;
    }
    GetModuleFileNameA(py, module, sizeof(module));
    snprintf(chosen, sizeof(chosen), "Python's %s (on the DLL search path)", module);
    return 0;
}

/* 0 if python3.dll is in the process (it was, or it is now loaded); else
 * REPORT says what was tried.  A failed search is done again by the next call. */
int runtime_ensure(char *report, size_t size) {
    int status;
    plat_lock(&lock);
    if (!ready) {
        char tried[8192] = "";
        if (GetModuleHandleA(PY_DLL) || find_runtime(tried, sizeof(tried)) == 0) {
            ready = 1;
        } else {
            snprintf(report, size,
                     "this FMU runs its model in Python and found no Python runtime "
                     "(" PY_DLL "). Tried:%s\nIt needs 64-bit CPython 3.9 or newer with numpy "
                     "1.26 or newer (numba too, for speed): install one (python.org, then "
                     "py -m pip install numpy numba) and set " ENV_VAR " to its interpreter "
                     "(e.g. " ENV_VAR "=C:\\Python312\\python.exe) or put its folder on the "
                     "PATH; see documentation/index.html in the FMU.", tried);
        }
    }
    status = ready ? 0 : 1;
    plat_unlock(&lock);
    return status;
}

/* The python3.dll the shim loaded, described; "" if the host had Python. */
const char *runtime_chosen(void) { return chosen; }

/* Nothing to set around the first instance: CPython finds its home from
 * its DLL's folder. */
void runtime_enter(void) {}
void runtime_leave(void) {}

#endif
