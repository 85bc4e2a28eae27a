/*
 * The platform layer on POSIX (Linux): dlopen, dladdr, pthread mutexes.
 * The whole file is empty on Windows (platform_win32.c serves there).
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#ifndef _WIN32

#include <dlfcn.h>
#include <stdio.h>
#include <string.h>

static char open_error[4096] = "";

void *plat_open(const char *path, int global) {
    void *lib = dlopen(path, RTLD_NOW | (global ? RTLD_GLOBAL : RTLD_LOCAL));
    if (!lib) {
        const char *why = dlerror();
        snprintf(open_error, sizeof(open_error), "%s", why ? why : path);
    }
    return lib;
}

const char *plat_open_error(void) { return open_error; }

void *plat_sym(void *lib, const char *name) { return dlsym(lib, name); }

void *plat_process_sym(const char *name) { return dlsym(RTLD_DEFAULT, name); }

int plat_self(char *path, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&plat_self, &info) || !info.dli_fname) return 1;
    if (strlen(info.dli_fname) >= size) return 1;
    strcpy(path, info.dli_fname);
    return 0;
}

int plat_pin_self(void) {
    char path[4096];
    if (plat_self(path, sizeof(path))) return 1;
    return dlopen(path, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) ? 0 : 1;
}

void plat_lock(plat_mutex *m) { pthread_mutex_lock(m); }
void plat_unlock(plat_mutex *m) { pthread_mutex_unlock(m); }

#endif
