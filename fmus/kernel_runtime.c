/*
 * The runtime the shipped C kernels need outside numba
 * (native/libauv2sm_kernels.so, linked by fmus/kernels.py).
 *
 * A kernel's object code, as numba saved it, calls numba's runtime (NRT: the
 * memory of the arrays it allocates) and numba's helper library (the
 * interpreter lock and the raising of an exception).  In a numba process
 * those come from numba's extension modules; here they are defined once,
 * with numba's semantics and numba's MemInfo layout (the compiled code
 * reads and changes MemInfo fields itself: it increments and decrements
 * refct inline and calls NRT_MemInfo_call_dtor at zero).  It is written
 * against numba 0.68 (fmus/kernels.py NATIVE_NUMBA: the build makes no
 * library with another numba; the manifest records the version).
 *
 * Ported from numba (numba/core/runtime/nrt.cpp, numba/_helperlib.c,
 * numba/core/serialize.py), which is under this license:
 *
 *   Copyright (c) 2012, Anaconda, Inc.
 *   All rights reserved.
 *
 *   Redistribution and use in source and binary forms, with or without
 *   modification, are permitted provided that the following conditions are
 *   met:
 *
 *   Redistributions of source code must retain the above copyright notice,
 *   this list of conditions and the following disclaimer.
 *
 *   Redistributions in binary form must reproduce the above copyright
 *   notice, this list of conditions and the following disclaimer in the
 *   documentation and/or other materials provided with the distribution.
 *
 *   THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS
 *   "AS IS" AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT
 *   LIMITED TO, THE IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR
 *   A PARTICULAR PURPOSE ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT
 *   HOLDER OR CONTRIBUTORS BE LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL,
 *   SPECIAL, EXEMPLARY, OR CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT
 *   LIMITED TO, PROCUREMENT OF SUBSTITUTE GOODS OR SERVICES; LOSS OF USE,
 *   DATA, OR PROFITS; OR BUSINESS INTERRUPTION) HOWEVER CAUSED AND ON ANY
 *   THEORY OF LIABILITY, WHETHER IN CONTRACT, STRICT LIABILITY, OR TORT
 *   (INCLUDING NEGLIGENCE OR OTHERWISE) ARISING IN ANY WAY OUT OF THE USE
 *   OF THIS SOFTWARE, EVEN IF ADVISED OF THE POSSIBILITY OF SUCH DAMAGE.
 *
 * Two symbols numba binds itself, which a linker binds otherwise: numba
 * maps the symbol PyExc_X to the exception class (id(X)), where libpython's
 * PyExc_X is a variable holding its address, so the library's calls of
 * PyErr_SetString and PyErr_SetNone are wrapped (ld --wrap) to read the
 * variable (exception_class); and numba sets each function's environment
 * global (_ZN08NumbaEnv...) to its Environment object when it loads the
 * code, so auv2sm_kernels_init points every one of them (the build lists
 * them in auv2sm_environments, with the PyExc variables the code names in
 * auv2sm_exception_variables) at an Environment of this runtime.
 *
 * The Python C API is not linked: the library is loaded into a process that
 * runs Python (pythonfmu's binary embeds it and loads libpython with global
 * symbols, as extension modules need), like an extension module.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <frameobject.h>

#if PY_VERSION_HEX >= 0x030B0000 && PY_VERSION_HEX < 0x030C0000
/* 3.11 has no API to set a new frame's line number: numba writes the field */
#define Py_BUILD_CORE
#include <internal/pycore_frame.h>
#undef Py_BUILD_CORE
#endif

#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))

/* ---- numba's runtime (nrt.cpp) ---- */

typedef void (*NRT_dtor_function)(void *ptr, size_t size, void *info);

typedef struct {
    void *(*malloc)(size_t size, void *opaque_data);
    void *(*realloc)(void *ptr, size_t new_size, void *opaque_data);
    void (*free)(void *ptr, void *opaque_data);
    void *opaque_data;
} NRT_ExternalAllocator;

/* numba's struct MemInfo, field for field (the compiled code indexes it) */
typedef struct {
    atomic_size_t refct;
    NRT_dtor_function dtor;
    void *dtor_info;
    void *data;
    size_t size;
    NRT_ExternalAllocator *external_allocator;
} NRT_MemInfo;

/* blocks from NRT_Allocate not yet given to NRT_Free (numba's stats:
 * alloc - free), and all it gave: a test reads them to see that nothing
 * leaks */
static atomic_llong live, allocated;

EXPORT long long auv2sm_nrt_live(void) { return atomic_load(&live); }

EXPORT long long auv2sm_nrt_allocated(void) { return atomic_load(&allocated); }

EXPORT void *NRT_Allocate(size_t size)
{
    void *ptr = malloc(size);
    if (ptr != NULL) {
        atomic_fetch_add(&live, 1);
        atomic_fetch_add(&allocated, 1);
    }
    return ptr;
}

EXPORT void NRT_Free(void *ptr)
{
    free(ptr);
    atomic_fetch_sub(&live, 1);
}

static void meminfo_init(NRT_MemInfo *mi, void *data, size_t size, NRT_dtor_function dtor,
                         void *dtor_info)
{
    atomic_init(&mi->refct, 1);
    mi->dtor = dtor;
    mi->dtor_info = dtor_info;
    mi->data = data;
    mi->size = size;
    mi->external_allocator = NULL;
}

/* the MemInfo and its data in one block, the data right after the MemInfo */
static void *allocate_meminfo_and_data(size_t size, NRT_MemInfo **mi)
{
    char *base = NRT_Allocate(sizeof(NRT_MemInfo) + size);
    *mi = (NRT_MemInfo *)base;
    return base == NULL ? NULL : base + sizeof(NRT_MemInfo);
}

EXPORT NRT_MemInfo *NRT_MemInfo_alloc(size_t size)
{
    NRT_MemInfo *mi;
    void *data = allocate_meminfo_and_data(size, &mi);
    if (data == NULL)
        return NULL;
    meminfo_init(mi, data, size, NULL, NULL);
    return mi;
}

EXPORT NRT_MemInfo *NRT_MemInfo_alloc_aligned(size_t size, unsigned align)
{
    NRT_MemInfo *mi;
    char *base = allocate_meminfo_and_data(size + 2 * (size_t)align, &mi);
    if (base == NULL)
        return NULL;
    size_t remainder = (align & (align - 1)) == 0 ? (uintptr_t)base & (align - 1)
                                                  : (uintptr_t)base % align;
    meminfo_init(mi, base + (remainder == 0 ? 0 : align - remainder), size, NULL, NULL);
    return mi;
}

/* the destructor (if any), then the MemInfo's block goes back */
EXPORT void NRT_MemInfo_call_dtor(NRT_MemInfo *mi)
{
    if (mi->dtor != NULL)
        mi->dtor(mi->data, mi->size, mi->dtor_info);
    if (mi->external_allocator != NULL)
        mi->external_allocator->free(mi, mi->external_allocator->opaque_data);
    else
        NRT_Free(mi);
}

/* ---- what numba binds when it loads the code ---- */

/* generated by the build (fmus/kernels.py): NULL-terminated */
extern void **const auv2sm_environments[];
extern PyObject **const auv2sm_exception_variables[];

/* numba's EnvironmentObject (_dynfunc.c): the code reads its fields */
typedef struct {
    PyObject_HEAD
    PyObject *globals;
    PyObject *consts;
} Environment;

static PyTypeObject environment_type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "auv2sm_kernels.Environment",
    .tp_basicsize = sizeof(Environment),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "the environment of the native kernels (numba's Environment)",
};

/* Point every environment global at one Environment (empty globals and
 * constants: the kernels are compiled in nopython mode and use neither).
 * Call it once, before a kernel runs; 0 on success. */
EXPORT int auv2sm_kernels_init(void)
{
    static Environment *env = NULL;
    PyGILState_STATE gil = PyGILState_Ensure();
    int status = 0;
    if (env == NULL) {
        if (PyType_Ready(&environment_type) < 0 ||
                (env = PyObject_New(Environment, &environment_type)) == NULL) {
            PyErr_Clear();
            status = -1;
        } else {
            env->globals = PyDict_New();
            env->consts = PyList_New(0);
            if (env->globals == NULL || env->consts == NULL) {
                PyErr_Clear();
                status = -1;
            }
        }
    }
    for (size_t i = 0; status == 0 && auv2sm_environments[i] != NULL; i++)
        *auv2sm_environments[i] = env;
    PyGILState_Release(gil);
    return status;
}

/* The exception class ``type`` stands for: numba's code passes the address
 * of the symbol PyExc_X as the class X */
static PyObject *exception_class(PyObject *type)
{
    for (size_t i = 0; auv2sm_exception_variables[i] != NULL; i++)
        if (type == (PyObject *)auv2sm_exception_variables[i])
            return *auv2sm_exception_variables[i];
    return type;
}

void __real_PyErr_SetString(PyObject *type, const char *message);
void __real_PyErr_SetNone(PyObject *type);

void __wrap_PyErr_SetString(PyObject *type, const char *message)
{
    __real_PyErr_SetString(exception_class(type), message);
}

void __wrap_PyErr_SetNone(PyObject *type) { __real_PyErr_SetNone(exception_class(type)); }

/* ---- numba's helper library (_helperlib.c) ---- */

EXPORT void numba_gil_ensure(PyGILState_STATE *state) { *state = PyGILState_Ensure(); }

EXPORT void numba_gil_release(PyGILState_STATE *state) { PyGILState_Release(*state); }

/* Straight from numba's numba_attempt_nocopy_reshape (itself NumPy's
 * _attempt_nocopy_reshape): the strides of ``newdims`` over the data of
 * ``dims``/``strides`` without a copy; 0 if a copy is needed. */
EXPORT int numba_attempt_nocopy_reshape(Py_ssize_t nd, const Py_ssize_t *dims,
                                        const Py_ssize_t *strides, Py_ssize_t newnd,
                                        const Py_ssize_t *newdims, Py_ssize_t *newstrides,
                                        Py_ssize_t itemsize, int is_f_order)
{
    enum { MAXDIMS = 64 };
    Py_ssize_t olddims[MAXDIMS], oldstrides[MAXDIMS], np, op, last_stride;
    int oldnd = 0, oi, oj, ok, ni, nj, nk;

    for (oi = 0; oi < nd; oi++) {  /* axes of length 1 do not matter */
        if (dims[oi] != 1) {
            olddims[oldnd] = dims[oi];
            oldstrides[oldnd] = strides[oi];
            oldnd++;
        }
    }
    np = 1;
    for (ni = 0; ni < newnd; ni++)
        np *= newdims[ni];
    op = 1;
    for (oi = 0; oi < oldnd; oi++)
        op *= olddims[oi];
    if (np != op)
        return 0;
    if (np == 0) {  /* any strides do for no elements */
        for (ni = 0; ni < newnd; ni++)
            newstrides[ni] = itemsize;
        return 1;
    }
    oi = 0;
    oj = 1;
    ni = 0;
    nj = 1;
    while (ni < newnd && oi < oldnd) {
        np = newdims[ni];
        op = olddims[oi];
        while (np != op) {
            if (np < op)
                np *= newdims[nj++];
            else
                op *= olddims[oj++];
        }
        for (ok = oi; ok < oj - 1; ok++) {
            if (is_f_order ? oldstrides[ok + 1] != olddims[ok] * oldstrides[ok]
                           : oldstrides[ok] != olddims[ok + 1] * oldstrides[ok + 1])
                return 0;
        }
        if (is_f_order) {
            newstrides[ni] = oldstrides[oi];
            for (nk = ni + 1; nk < nj; nk++)
                newstrides[nk] = newstrides[nk - 1] * newdims[nk - 1];
        } else {
            newstrides[nj - 1] = oldstrides[oj - 1];
            for (nk = nj - 1; nk > ni; nk--)
                newstrides[nk - 1] = newstrides[nk] * newdims[nk];
        }
        ni = nj++;
        oi = oj++;
    }
    last_stride = ni >= 1 ? newstrides[ni - 1] : itemsize;
    if (is_f_order)
        last_stride *= newdims[ni - 1];
    for (nk = ni; nk < newnd; nk++)
        newstrides[nk] = last_stride;
    return 1;
}

/* An attribute of a module, imported on first use and kept (numba keeps
 * its unpickler the same way); NULL with the error set if it fails. */
static PyObject *module_attribute(PyObject **cache, const char *module, const char *name)
{
    if (*cache == NULL) {
        PyObject *mod = PyImport_ImportModule(module);
        if (mod == NULL)
            return NULL;
        *cache = PyObject_GetAttrString(mod, name);
        Py_DECREF(mod);
    }
    return *cache;
}

/* The exception info pickled into the kernel: ``(class, args, location)``.
 * numba unpickles it with its cloudpickle, which writes plain pickles;
 * Python's pickle reads them.  Like numba, one object per pickle is kept
 * (by the pickle's address and hash), so a second raise does not unpickle
 * again. */
EXPORT PyObject *numba_unpickle(const char *data, int n, const char *hashed)
{
    static PyObject *loads = NULL, *memo = NULL;
    PyObject *key, *obj, *buf;

    if (module_attribute(&loads, "pickle", "loads") == NULL)
        return NULL;
    if (memo == NULL && (memo = PyDict_New()) == NULL)
        return NULL;
    key = Py_BuildValue("(Ny#)", PyLong_FromVoidPtr((void *)data), hashed, (Py_ssize_t)20);
    if (key == NULL)
        return NULL;
    obj = PyDict_GetItemWithError(memo, key);
    if (obj != NULL) {
        Py_DECREF(key);
        Py_INCREF(obj);
        return obj;
    }
    if (PyErr_Occurred() || (buf = PyBytes_FromStringAndSize(data, n)) == NULL) {
        Py_DECREF(key);
        return NULL;
    }
    obj = PyObject_CallOneArg(loads, buf);
    Py_DECREF(buf);
    if (obj != NULL && PyDict_SetItem(memo, key, obj) < 0)
        Py_CLEAR(obj);
    Py_DECREF(key);
    return obj;
}

/* numba.core.serialize.runtime_build_excinfo_struct: the pickled
 * ``(class, args, location)`` of an exception raised with values known at
 * run time only, whose args hold a placeholder (an llvmlite IR value) for
 * each; ``exc_args`` are those values, in order. */
EXPORT PyObject *numba_runtime_build_excinfo_struct(PyObject *static_exc, PyObject *exc_args)
{
    static PyObject *loads = NULL;
    PyObject *exc, *static_args, *loc, *real_args, *unpacked, *name, *ir, *value_class = NULL;
    PyObject *result = NULL;
    Py_ssize_t i, k = 0;

    if (module_attribute(&loads, "pickle", "loads") == NULL)
        return NULL;
    unpacked = PyObject_CallOneArg(loads, static_exc);
    if (unpacked == NULL)
        return NULL;
    if (!PyArg_ParseTuple(unpacked, "OOO", &exc, &static_args, &loc) ||
            !PyTuple_Check(static_args) || !PyTuple_Check(exc_args)) {
        Py_DECREF(unpacked);
        return NULL;
    }
    /* the pickle imported llvmlite.ir if it holds a placeholder */
    name = PyUnicode_FromString("llvmlite.ir");
    ir = name != NULL ? PyImport_GetModule(name) : NULL;
    Py_XDECREF(name);
    if (ir != NULL) {
        value_class = PyObject_GetAttrString(ir, "Value");
        Py_DECREF(ir);
    }
    if (PyErr_Occurred()) {
        Py_XDECREF(value_class);
        Py_DECREF(unpacked);
        return NULL;
    }
    real_args = PyTuple_New(PyTuple_GET_SIZE(static_args));
    if (real_args == NULL)
        goto done;
    for (i = 0; i < PyTuple_GET_SIZE(static_args); i++) {
        PyObject *arg = PyTuple_GET_ITEM(static_args, i);
        int placeholder = value_class != NULL ? PyObject_IsInstance(arg, value_class) : 0;
        if (placeholder < 0)
            goto done;
        if (placeholder) {
            if (k >= PyTuple_GET_SIZE(exc_args)) {
                PyErr_SetString(PyExc_RuntimeError, "fewer exception values than placeholders");
                goto done;
            }
            arg = PyTuple_GET_ITEM(exc_args, k++);
        }
        Py_INCREF(arg);
        PyTuple_SET_ITEM(real_args, i, arg);
    }
    result = PyTuple_Pack(3, exc, real_args, loc);
done:
    Py_XDECREF(real_args);
    Py_XDECREF(value_class);
    Py_DECREF(unpacked);
    return result;
}

/* CPython's _PyTraceback_Add, as numba's traceback_add: a frame for the
 * kernel's source line in the traceback of the current exception. */
static void traceback_add(const char *funcname, const char *filename, int lineno)
{
    PyObject *globals, *exc, *val, *tb;
    PyCodeObject *code;
    PyFrameObject *frame;

    PyErr_Fetch(&exc, &val, &tb);
    globals = PyDict_New();
    if (globals == NULL)
        goto error;
    code = PyCode_NewEmpty(filename, funcname, lineno);
    if (code == NULL) {
        Py_DECREF(globals);
        goto error;
    }
    frame = PyFrame_New(PyThreadState_Get(), code, globals, NULL);
    Py_DECREF(globals);
    Py_DECREF(code);
    if (frame == NULL)
        goto error;
#if PY_VERSION_HEX < 0x030C0000  /* 3.12 takes it from the code object */
    frame->f_lineno = lineno;
#endif
    PyErr_Restore(exc, val, tb);
    PyTraceBack_Here(frame);
    Py_DECREF(frame);
    return;
error:
#if PY_VERSION_HEX >= 0x030C0000
    _PyErr_ChainExceptions1(val);
#else
    _PyErr_ChainExceptions(exc, val, tb);
#endif
}

static void traceback_add_loc(PyObject *loc)
{
    if (loc != NULL && loc != Py_None && PyTuple_Check(loc) && PyTuple_GET_SIZE(loc) >= 3) {
        const char *funcname = PyUnicode_AsUTF8(PyTuple_GET_ITEM(loc, 0));
        const char *filename = PyUnicode_AsUTF8(PyTuple_GET_ITEM(loc, 1));
        int lineno = (int)PyLong_AsLong(PyTuple_GET_ITEM(loc, 2));
        if (funcname != NULL && filename != NULL)
            traceback_add(funcname, filename, lineno);
    }
}

/* ``raise`` with no argument: the exception being handled again */
static int reraise(void)
{
    PyObject *type, *value, *tb;
    PyErr_GetExcInfo(&type, &value, &tb);
    if (type == NULL || type == Py_None) {
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(tb);
        PyErr_SetString(PyExc_RuntimeError, "No active exception to reraise");
        return 0;
    }
    PyErr_Restore(type, value, tb);
    return 1;
}

/* ``raise exc(*value)`` for a class, ``raise exc`` for an instance */
static int process_raise(PyObject *exc, PyObject *value)
{
    if (exc == Py_None)
        return reraise();
    if (PyExceptionClass_Check(exc)) {
        PyObject *instance = PyObject_CallObject(exc, value);
        if (instance == NULL)
            return 0;
        if (!PyExceptionInstance_Check(instance)) {
            PyErr_SetString(PyExc_TypeError, "exceptions must derive from BaseException");
            Py_DECREF(instance);
            return 0;
        }
        Py_DECREF(instance);
        PyErr_SetObject(exc, value);
        return 1;
    }
    if (PyExceptionInstance_Check(exc)) {
        PyErr_SetObject(PyExceptionInstance_Class(exc), exc);
        return 0;
    }
    PyErr_SetString(PyExc_TypeError, "exceptions must derive from BaseException");
    return 0;
}

/* Set the Python error of ``exc_packed``: ``(class or instance, args,
 * location)`` from a kernel, else what to raise; consumes the reference. */
EXPORT int numba_do_raise(PyObject *exc_packed)
{
    PyObject *exc = NULL, *value = NULL, *loc = NULL;
    int status;

    if (PyTuple_CheckExact(exc_packed)) {
        if (!PyArg_ParseTuple(exc_packed, "OOO", &exc, &value, &loc)) {
            traceback_add_loc(loc);
            return 0;
        }
    } else {
        exc = exc_packed;
    }
    status = process_raise(exc, value);
    traceback_add_loc(loc);
    Py_DECREF(exc_packed);
    return status;
}
