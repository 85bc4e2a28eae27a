/*
 * Finding and loading a Python runtime in a host that has none (POSIX;
 * runtime_win32.c on Windows).
 *
 * pythonfmu's binary calls the Python C API but does not link libpython:
 * loaded into a process without Python (a C host: fmusim, fmuCheck,
 * OMSimulator, Simulink...) its dlopen fails with "undefined symbol:
 * _Py_NoneStruct".  So before the first instance the shim looks for Python:
 *
 *   - the host process has Python already (fmpy, libcosimpy, a Python
 *     master; or a host started with LD_PRELOAD=libpython, as
 *     `python -m fmus.hostenv` prints): nothing is changed;
 *   - else the runtime this FMU carries, if it was built --standalone
 *     (resources/python/, named in resources/auv2sm-runtime.txt: libpython,
 *     the standard library, numpy, numba): loaded with no interpreter run;
 *   - else, if AUV2SM_PYTHON is set, the interpreter it names and no other
 *     (the user's choice: if it does not fit, the error says why);
 *   - else the interpreter the FMU was built with, if it is still there
 *     (its path is in resources/auv2sm-python.txt), then python3 on the PATH
 *     (/usr/local/bin:/usr/bin:/bin if PATH is not set).
 *
 * Each candidate is run once with PROBE, which prints its version, its base
 * prefix, where its shared libpython is, its sys.path and whether numpy
 * imports.  The first of version MIN_MAJOR.MIN_MINOR or newer whose numpy
 * imports and whose libpython loads is used: libpython is loaded with global
 * symbols (RTLD_GLOBAL), so that pythonfmu's binary finds them, and
 * PYTHONHOME and PYTHONPATH are set to that interpreter's prefix and paths
 * while pythonfmu's binary starts its interpreter (the first inner
 * fmi2Instantiate), then restored: the host's environment is left as it was.
 * When none fits, fmi2Instantiate fails with a message that lists what was
 * tried, why each did not fit and what to install or set.
 */
#include "shim.h"  /* first: it defines _GNU_SOURCE */

#ifndef _WIN32  /* runtime_win32.c serves on Windows */

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

extern char **environ;

#define ENV_VAR "AUV2SM_PYTHON"
#define RECORD "/resources/auv2sm-python.txt"
#define CARRIED "/resources/auv2sm-runtime.txt"
#define CARRIED_HOME "/resources/python"
#define DEFAULT_PATH "/usr/local/bin:/usr/bin:/bin"
#define MIN_MAJOR 3
#define MIN_MINOR 9
#define PROBE_SECONDS 60

/* Written for any Python, 2.7 included, so that an old one says its version. */
static const char PROBE[] =
    "import os, sys\n"
    "w = sys.stdout.write\n"
    "w('version %d.%d.%d\\n' % tuple(sys.version_info[:3]))\n"
    "if sys.version_info < (3, 9): w('end\\n'); sys.exit(0)\n"
    "import importlib.util, sysconfig\n"
    "w('executable %s\\n' % sys.executable)\n"
    "w('prefix %s\\n' % sys.base_prefix)\n"
    "for k in ('LIBDIR', 'INSTSONAME', 'LDLIBRARY', 'Py_GIL_DISABLED'):\n"
    "    w('%s %s\\n' % (k, sysconfig.get_config_var(k) or ''))\n"
    "for p in sys.path[1:]:\n"
    "    if p and os.path.isdir(p) and ':' not in p and '\\n' not in p: w('path %s\\n' % p)\n"
    "try:\n"
    "    import numpy\n"
    "    v = tuple(int(x) for x in numpy.__version__.split('.')[:2])\n"
    "    w('numpy %s %s\\n' % (numpy.__version__, 'ok' if v >= (1, 26) else 'old'))\n"
    "except Exception as e:\n"
    "    w('nonumpy %s: %s\\n' % (type(e).__name__, str(e).splitlines()[0] if str(e) else ''))\n"
    "w('numba %s\\n' % ('yes' if importlib.util.find_spec('numba') else 'no'))\n"
    "w('end\\n')\n";

typedef struct {
    char version[64];
    char executable[4096];
    char prefix[4096];
    char libdir[4096];
    char soname[256];
    char ldlibrary[256];
    char paths[32768];
    char numpy[256];     /* "<version> ok", "<version> old" */
    char nonumpy[512];   /* why numpy did not import */
    char numba[8];
    char nogil[8];       /* "1": a free-threaded build */
    int complete;        /* the probe got to its end */
} Probe;

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static int ready = 0;                  /* Python is in the process */
static char chosen[8192] = "";         /* the interpreter loaded, described */
static char home[4096], pypath[32768]; /* to set while the interpreter starts */
static int set_env = 0;
static char *saved_home = NULL, *saved_path = NULL;
static int had_home = 0, had_path = 0;

/* snprintf, cutting what does not fit (the messages are for people). */
static void setf(char *buf, size_t size, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void setf(char *buf, size_t size, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, size, fmt, ap);
    va_end(ap);
}

static void copy(char *dst, size_t size, const char *src) { setf(dst, size, "%s", src); }

static void parse_line(Probe *p, char *line) {
    char *value = strchr(line, ' ');
    if (!value) {
        if (strcmp(line, "end") == 0) p->complete = 1;
        return;
    }
    *value++ = '\0';
    if (strcmp(line, "version") == 0) copy(p->version, sizeof(p->version), value);
    else if (strcmp(line, "executable") == 0) copy(p->executable, sizeof(p->executable), value);
    else if (strcmp(line, "prefix") == 0) copy(p->prefix, sizeof(p->prefix), value);
    else if (strcmp(line, "LIBDIR") == 0) copy(p->libdir, sizeof(p->libdir), value);
    else if (strcmp(line, "INSTSONAME") == 0) copy(p->soname, sizeof(p->soname), value);
    else if (strcmp(line, "LDLIBRARY") == 0) copy(p->ldlibrary, sizeof(p->ldlibrary), value);
    else if (strcmp(line, "numpy") == 0) copy(p->numpy, sizeof(p->numpy), value);
    else if (strcmp(line, "nonumpy") == 0) copy(p->nonumpy, sizeof(p->nonumpy), value);
    else if (strcmp(line, "numba") == 0) copy(p->numba, sizeof(p->numba), value);
    else if (strcmp(line, "Py_GIL_DISABLED") == 0) copy(p->nogil, sizeof(p->nogil), value);
    else if (strcmp(line, "path") == 0 && strlen(p->paths) + strlen(value) + 2 < sizeof(p->paths)) {
        if (p->paths[0]) strcat(p->paths, ":");
        strcat(p->paths, value);
    }
}

/* Run EXE with PROBE, its output parsed into P; 0 if it ran, else why not in WHY. */
static int run_probe(const char *exe, Probe *p, char *why, size_t size) {
    int out[2];
    pid_t pid;
    posix_spawn_file_actions_t actions;
    char *argv[] = {(char *)exe, "-c", (char *)PROBE, NULL};
    char buf[65536], line[40000];
    size_t got = 0, used = 0;
    memset(p, 0, sizeof(*p));
    if (pipe2(out, O_CLOEXEC) != 0) {
        setf(why, size, "cannot make a pipe (%s)", strerror(errno));
        return 1;
    }
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
    int err = posix_spawn(&pid, exe, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(out[1]);
    if (err != 0) {
        close(out[0]);
        setf(why, size, "cannot run it (%s)", strerror(err));
        return 1;
    }
    time_t deadline = time(NULL) + PROBE_SECONDS;
    for (;;) {
        struct pollfd fd = {out[0], POLLIN, 0};
        int left = (int)(deadline - time(NULL));
        if (left <= 0 || poll(&fd, 1, left * 1000) == 0) {
            kill(pid, SIGKILL);
            break;
        }
        ssize_t n = read(out[0], buf + got, sizeof(buf) - 1 - got);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        got += (size_t)n;
        if (got >= sizeof(buf) - 1) break;
    }
    close(out[0]);
    while (waitpid(pid, NULL, 0) < 0 && errno == EINTR) {}
    buf[got] = '\0';
    for (size_t i = 0; i < got; i++) {
        if (buf[i] == '\n') {
            line[used] = '\0';
            parse_line(p, line);
            used = 0;
        } else if (used + 1 < sizeof(line)) {
            line[used++] = buf[i];
        }
    }
    if (!p->version[0]) {
        setf(why, size, "it ran but did not answer as a Python interpreter");
        return 1;
    }
    return 0;
}

/* Load the shared libpython P names; 0 if loaded, else why not in WHY. */
static int load_libpython(const Probe *p, char *why, size_t size) {
    char path[8192];
    const char *names[] = {p->soname, p->ldlibrary};
    why[0] = '\0';
    for (int i = 0; i < 2; i++) {
        size_t n = strlen(names[i]);
        if (!n || (n > 2 && strcmp(names[i] + n - 2, ".a") == 0)) continue;
        setf(path, sizeof(path), "%s/%s", p->libdir, names[i]);
        if (access(path, R_OK) != 0) continue;
        if (dlopen(path, RTLD_NOW | RTLD_GLOBAL)) return 0;
        setf(why, size, "its libpython %s does not load (%s)", path, dlerror());
        return 1;
    }
    if (p->soname[0] && dlopen(p->soname, RTLD_NOW | RTLD_GLOBAL)) return 0;
    setf(why, size, "it has no shared libpython (no %s in %s: an interpreter built "
             "without --enable-shared, or its libpython package is not installed)",
             p->soname[0] ? p->soname : p->ldlibrary, p->libdir[0] ? p->libdir : "its LIBDIR");
    return 1;
}

/* Try the interpreter EXE (found as WHERE): 0 if it is now loaded, else a
 * line of TRIED says why it does not fit. */
static int try_interpreter(const char *exe, const char *where, char *tried, size_t size) {
    Probe *p = (Probe *)calloc(1, sizeof(Probe));
    char why[8192];
    int major = 0, minor = 0;
    if (!p) return 1;
    if (run_probe(exe, p, why, sizeof(why)) != 0) {
        appendf(tried, size, "\n  - %s%s: %s", where, exe, why);
        free(p);
        return 1;
    }
    sscanf(p->version, "%d.%d", &major, &minor);
    if (major < MIN_MAJOR || (major == MIN_MAJOR && minor < MIN_MINOR)) {
        appendf(tried, size, "\n  - %s%s: Python %s, older than %d.%d", where, exe,
                p->version, MIN_MAJOR, MIN_MINOR);
    } else if (strcmp(p->nogil, "1") == 0) {
        appendf(tried, size, "\n  - %s%s: Python %s is a free-threaded build; pythonfmu's "
                "binary needs one with the GIL (python3, not python3t)", where, exe, p->version);
    } else if (!p->complete) {
        appendf(tried, size, "\n  - %s%s: Python %s did not finish the check (killed "
                "after %d s, or it failed)", where, exe, p->version, PROBE_SECONDS);
    } else if (!p->numpy[0]) {
        appendf(tried, size, "\n  - %s%s: Python %s cannot import numpy (%s)", where, exe,
                p->version, p->nonumpy);
    } else if (strstr(p->numpy, " old")) {
        appendf(tried, size, "\n  - %s%s: Python %s has numpy %.*s, older than 1.26", where,
                exe, p->version, (int)strcspn(p->numpy, " "), p->numpy);
    } else if (load_libpython(p, why, sizeof(why)) != 0) {
        appendf(tried, size, "\n  - %s%s: Python %s: %s", where, exe, p->version, why);
    } else {
        copy(home, sizeof(home), p->prefix);
        copy(pypath, sizeof(pypath), p->paths);
        set_env = 1;
        int other = p->executable[0] && strcmp(p->executable, exe) != 0;
        setf(chosen, sizeof(chosen), "Python %s (%s%s%s%s; numpy %.*s%s), home %s",
                 p->version, where, exe, other ? ", that is " : "", other ? p->executable : "",
                 (int)strcspn(p->numpy, " "), p->numpy,
                 strcmp(p->numba, "yes") == 0 ? ", numba" : "; numba absent: the model runs "
                 "uncompiled, slower", p->prefix);
        free(p);
        return 0;
    }
    free(p);
    return 1;
}

/* The interpreter path recorded at build time, in PATH; 0 if there is one. */
static int recorded(char *path, size_t size) {
    char file[4096];
    if (fmu_folder(file, sizeof(file) - sizeof(RECORD))) return 1;
    strcat(file, RECORD);
    FILE *f = fopen(file, "r");
    if (!f) return 1;
    char *line = fgets(path, (int)size, f);
    fclose(f);
    if (!line) return 1;
    path[strcspn(path, "\r\n")] = '\0';
    return path[0] ? 0 : 1;
}

static int executable(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode) && access(path, X_OK) == 0;
}

/* The runtime this FMU carries (built --standalone): 1 if it has none, 0 if
 * loaded, -1 (why in TRIED) if it does not load. */
static int carried_runtime(char *tried, size_t size) {
    char root[4096], file[4200], line[4096], lib[8400] = "", path[8400] = "", version[64] = "";
    if (fmu_folder(root, sizeof(root) - sizeof(CARRIED_HOME))) return 1;
    setf(file, sizeof(file), "%s%s", root, CARRIED);
    FILE *f = fopen(file, "r");
    if (!f) return 1;
    strcat(root, CARRIED_HOME);
    while (fgets(line, sizeof(line), f)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (strncmp(line, "libpython ", 10) == 0) setf(lib, sizeof(lib), "%s/%s", root, line + 10);
        else if (strncmp(line, "path ", 5) == 0) setf(path, sizeof(path), "%s/%s", root, line + 5);
        else if (strncmp(line, "version ", 8) == 0) copy(version, sizeof(version), line + 8);
    }
    fclose(f);
    if (!lib[0] || !dlopen(lib, RTLD_NOW | RTLD_GLOBAL)) {
        const char *why = lib[0] ? dlerror() : "no libpython line";
        appendf(tried, size, "\n  - the runtime this FMU carries, %s: does not load (%s)",
                lib[0] ? lib : file, why ? why : "");
        return -1;
    }
    copy(home, sizeof(home), root);
    copy(pypath, sizeof(pypath), path);
    set_env = 1;
    setf(chosen, sizeof(chosen), "Python %s carried by this FMU, home %s", version, root);
    return 0;
}

static int find_runtime(char *tried, size_t size) {
    char exe[4096];
    if (carried_runtime(tried, size) == 0) return 0;
    const char *named = getenv(ENV_VAR);
    if (named && named[0]) {
        if (executable(named)) return try_interpreter(named, ENV_VAR "=", tried, size);
        appendf(tried, size, "\n  - " ENV_VAR "=%s: no such executable file", named);
        return 1;
    }
    appendf(tried, size, "\n  - " ENV_VAR ": not set");
    if (recorded(exe, sizeof(exe)) == 0) {
        if (executable(exe)) {
            if (try_interpreter(exe, "the interpreter this FMU was built with, ", tried,
                                size) == 0)
                return 0;
        } else {
            appendf(tried, size, "\n  - the interpreter this FMU was built with, %s: no "
                    "longer there", exe);
        }
    }
    const char *path = getenv("PATH");
    if (!path) path = DEFAULT_PATH;
    int found = 0;
    for (const char *dir = path; *dir;) {
        size_t n = strcspn(dir, ":");
        if (n > 0 && n + 9 < sizeof(exe)) {
            setf(exe, sizeof(exe), "%.*s/python3", (int)n, dir);
            if (executable(exe)) {
                found = 1;
                if (try_interpreter(exe, "python3 on the PATH, ", tried, size) == 0) return 0;
            }
        }
        dir += n;
        if (*dir == ':') dir++;
    }
    if (!found) appendf(tried, size, "\n  - python3 on the PATH (%s): none", path);
    return 1;
}

/* 0 if Python is in the process (it was, or it is now loaded); else REPORT
 * says what was tried.  A failed search is done again by the next call. */
int runtime_ensure(char *report, size_t size) {
    int status;
    pthread_mutex_lock(&lock);
    if (!ready) {
        if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
            ready = 1;  /* a Python host, or libpython preloaded */
        } else {
            char tried[8192] = "";
            if (find_runtime(tried, sizeof(tried)) == 0) {
                ready = 1;
            } else {
                setf(report, size,
                         "this FMU runs its model in Python and found no usable Python "
                         "runtime. Tried:%s\nIt needs CPython %d.%d or newer with numpy 1.26 "
                         "or newer (numba too, for speed) and a shared libpython (most "
                         "distribution, pyenv and conda builds have one). Install one "
                         "(e.g. apt-get install python3-numpy, or pip install numpy numba) "
                         "and set " ENV_VAR " to its interpreter (e.g. " ENV_VAR
                         "=/usr/bin/python3) or put its python3 on the PATH; see "
                         "documentation/index.html in the FMU.",
                         tried, MIN_MAJOR, MIN_MINOR);
            }
        }
    }
    status = ready ? 0 : 1;
    pthread_mutex_unlock(&lock);
    return status;
}

/* The interpreter the shim loaded, described; "" if the host had Python. */
const char *runtime_chosen(void) { return chosen; }

/* The environment pythonfmu's binary starts the interpreter with, set around
 * its first fmi2Instantiate (when the shim loaded libpython itself). */
void runtime_enter(void) {
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!set_env || !initialized || initialized()) return;
    const char *h = getenv("PYTHONHOME"), *p = getenv("PYTHONPATH");
    had_home = h != NULL;
    had_path = p != NULL;
    saved_home = h ? strdup(h) : NULL;
    saved_path = p ? strdup(p) : NULL;
    setenv("PYTHONHOME", home, 1);
    setenv("PYTHONPATH", pypath, 1);
    set_env = 2;
}

void runtime_leave(void) {
    if (set_env != 2) return;
    if (had_home && saved_home) setenv("PYTHONHOME", saved_home, 1);
    else unsetenv("PYTHONHOME");
    if (had_path && saved_path) setenv("PYTHONPATH", saved_path, 1);
    else unsetenv("PYTHONPATH");
    free(saved_home);
    free(saved_path);
    saved_home = saved_path = NULL;
    set_env = 1;
}

#endif
