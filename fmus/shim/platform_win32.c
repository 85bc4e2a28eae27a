/*
 * The platform layer on Windows (win64, compiled with mingw-w64):
 * LoadLibrary, GetModuleFileName, slim reader/writer locks.  The whole file
 * is empty elsewhere (platform_posix.c serves there).
 *
 * A library is looked for with its own folder first
 * (LOAD_WITH_ALTERED_SEARCH_PATH), so that pythonfmu's DLL next to this one
 * is found wherever the host extracted the FMU.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#ifdef _WIN32

#include <stdio.h>
#include <string.h>
#include <windows.h>

static char open_error[4096] = "";

/* Windows' text for error code ERR, without the trailing line break. */
void plat_error_text(unsigned long err, char *out, size_t size) {
    char text[1024] = "";
    DWORD n = FormatMessageA(FORMAT_MESSAGE_FROM_SYSTEM | FORMAT_MESSAGE_IGNORE_INSERTS, NULL,
                             err, 0, text, sizeof(text), NULL);
    while (n > 0 && (text[n - 1] == '\n' || text[n - 1] == '\r' || text[n - 1] == ' '))
        text[--n] = '\0';
    snprintf(out, size, "Windows error %lu%s%s", err, n ? ": " : "", text);
}

void *plat_open(const char *path, int global) {
    (void)global;  /* a DLL's exports are always its own: there is no global namespace */
    HMODULE lib = LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    if (!lib) {
        char why[1200];
        DWORD err = GetLastError();
        plat_error_text(err, why, sizeof(why));
        snprintf(open_error, sizeof(open_error), "%s: %s%s", path, why,
                 err == ERROR_MOD_NOT_FOUND
                     ? " (it or a DLL it needs, such as python3.dll, is not found)" : "");
    }
    return (void *)lib;
}

const char *plat_open_error(void) { return open_error; }

void *plat_sym(void *lib, const char *name) {
    return (void *)GetProcAddress((HMODULE)lib, name);
}

/* NAME in the process's Python (python3.dll), the only library the shim asks
 * this of; NULL if Python is not loaded. */
void *plat_process_sym(const char *name) {
    HMODULE py = GetModuleHandleA("python3.dll");
    return py ? (void *)GetProcAddress(py, name) : NULL;
}

int plat_self(char *path, size_t size) {
    HMODULE self = NULL;
    if (!GetModuleHandleExA(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS |
                            GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCSTR)(void *)&plat_self, &self))
        return 1;
    DWORD n = GetModuleFileNameA(self, path, (DWORD)size);
    return n == 0 || n >= size ? 1 : 0;
}

int plat_pin_self(void) {
    HMODULE self = NULL;
    return GetModuleHandleExA(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS |
                              GET_MODULE_HANDLE_EX_FLAG_PIN,
                              (LPCSTR)(void *)&plat_pin_self, &self) ? 0 : 1;
}

void plat_lock(plat_mutex *m) { AcquireSRWLockExclusive((PSRWLOCK)m); }
void plat_unlock(plat_mutex *m) { ReleaseSRWLockExclusive((PSRWLOCK)m); }

#endif
