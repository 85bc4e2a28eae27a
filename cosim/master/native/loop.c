/*
 * The master's compiled loop: runs macro steps of a co-simulation from a
 * flat op program, calling the FMUs' C functions directly.
 *
 * The program is made by cosim/master/native/program.py from the plan the
 * algorithm (Jacobi, Gauss-Seidel) makes for each phase of the period
 * lcm(rates), so the FMUs see the calls of the Python loop in the same order
 * with the same values.  Every value lives in one array `values`: the
 * system's outputs first (checked for finiteness after every step), then the
 * inputs of each component, then recorded inputs nothing drives; an op
 * names offsets in it.
 *
 * An op is OP_WIDTH ints, its kind first:
 *   OP_COPY          dst, src, n       values[dst + i] = values[src + i]  (a connection)
 *   OP_SET_VALUE     dst, c            values[dst] = constants[c]         (an event's set)
 *   OP_ADD_VALUE     dst, c            values[dst] += constants[c]        (an event's add)
 *   OP_FMI2_SET_REAL fn, inst, vr, n, v   fmi2SetReal(inst, vrs + vr, n, values + v)
 *   OP_FMI2_GET_REAL fn, inst, vr, n, v   fmi2GetReal(...)
 *   OP_FMI2_DO_STEP  fn, inst, c       fmi2DoStep(inst, t_k, constants[c], 1), and
 *                                      times[inst] = t_k + constants[c] once it
 *                                      succeeded (the component's time, as the Python
 *                                      loop keeps it); for a model-exchange FMU
 *                                      me_do_step (me.c, the master's integrator) in
 *                                      its place, its stepper for inst
 *   OP_FMI3_SET_FLOAT64 fn, inst, vr, n, a, nv   fmi3SetFloat64(inst, vrs + vr, n, arrays[a], nv)
 *   OP_FMI3_GET_FLOAT64 fn, inst, vr, n, a, nv   fmi3GetFloat64(...)
 *                                      nv values for n value references (an array counts
 *                                      all its elements), at arrays[a]: in the system's
 *                                      values, or in a staging array
 *   OP_STAGE         a, m              arrays[a][arrays[a + 2][i]] = values[arrays[a + 1][i]]
 *   OP_UNSTAGE       a, m              values[arrays[a + 1][i]] = arrays[a][arrays[a + 2][i]]
 *                                      for i < m: the values of a part of an FMI 3.0 array,
 *                                      or of values not in array order, into and out of the
 *                                      staging array the call moves (which keeps the other
 *                                      elements as last set or read), as
 *                                      cosim/fmi/fmi3.py places them
 *   OP_FMI3_DO_STEP  fn, inst, c       fmi3DoStep, times[inst] as for fmi2DoStep
 * `fn` and `inst` index the tables of function pointers and instances.
 *
 * The input derivatives of a target from one source (a derivative link,
 * cosim/master/derivatives.py) before the target's step; `a` indexes the
 * table `arrays` of pointers to the link's arrays:
 *   OP_FMI2_GET_DERIVATIVES fn, inst, a, n   fmi2GetRealOutputDerivatives(inst, arrays[a],
 *                                            n, arrays[a + 1], arrays[a + 2])
 *                                            (value references, orders, derivatives)
 *   OP_FMI3_GET_DERIVATIVES fn, inst, a, n, m   fmi3GetOutputDerivatives(..., m): n value
 *                                            references, m values
 *   OP_SHIFT         c, k, m, a        the source's m values (offsets arrays[a]) and
 *                                      their k derivatives (arrays[a + 2], k x m)
 *                                      re-centred by the upper triangular matrix at
 *                                      constants[c] ((k + 1) x (k + 1), ones on its
 *                                      diagonal): the values into the target's
 *                                      inputs (offsets arrays[a + 1]), the
 *                                      derivatives into arrays[a + 3]
 *   OP_LINK_SET_REAL fn, inst, vr, n, v   fmi2SetReal of the re-centred inputs
 *   OP_FMI2_SET_DERIVATIVES fn, inst, a, n   fmi2SetRealInputDerivatives(...)
 * The link's calls are neither timed nor counted: the Python loop makes them
 * outside the observers' wrappers too.
 *
 * Every k-th step (and the last) the recorded values are copied into the
 * next free row of the recorder's block of rows.  run_steps() stops at the
 * first of: the last step asked for, the stop flag (a signal arrived), a
 * recorded row with no room left, the wall-time budget, an FMI status worse
 * than warning (op index and status kept), a non-finite output, an FMI 3.0
 * FMU asking to terminate.  Python then raises the error, applies events
 * and calls observers, and runs the next chunk.  With `call_seconds` set the
 * loop also adds up the wall time inside the FMI calls, with `op_calls` it
 * counts the calls of each op.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

/* The FMI functions the loop calls, as fmi2FunctionTypes.h and
   fmi3FunctionTypes.h declare them (statuses are enums: 0 OK, 1 warning,
   2 discard, 3 error, 4 fatal; fmi2Boolean is int, fmi3Boolean bool). */
enum { FMI_WARNING = 1, FMI_FATAL = 4 };
typedef int fmi2SetRealTYPE(void *c, const unsigned int vr[], size_t nvr, const double value[]);
typedef int fmi2GetRealTYPE(void *c, const unsigned int vr[], size_t nvr, double value[]);
typedef int fmi2DoStepTYPE(void *c, double currentCommunicationPoint,
                           double communicationStepSize, int noSetFMUStatePriorToCurrentPoint);
typedef int fmi3SetFloat64TYPE(void *instance, const uint32_t vr[], size_t nvr,
                               const double values[], size_t nValues);
typedef int fmi3GetFloat64TYPE(void *instance, const uint32_t vr[], size_t nvr,
                               double values[], size_t nValues);
typedef int fmi3DoStepTYPE(void *instance, double currentCommunicationPoint,
                           double communicationStepSize, bool noSetFMUStatePriorToCurrentPoint,
                           bool *eventHandlingNeeded, bool *terminateSimulation,
                           bool *earlyReturn, double *lastSuccessfulTime);
typedef int fmi2GetRealOutputDerivativesTYPE(void *c, const unsigned int vr[], size_t nvr,
                                             const int order[], double value[]);
typedef int fmi2SetRealInputDerivativesTYPE(void *c, const unsigned int vr[], size_t nvr,
                                            const int order[], const double value[]);
typedef int fmi3GetOutputDerivativesTYPE(void *instance, const uint32_t vr[], size_t nvr,
                                         const int32_t orders[], double values[],
                                         size_t nValues);

enum op_kind {
    OP_COPY, OP_SET_VALUE, OP_ADD_VALUE,
    OP_FMI2_SET_REAL, OP_FMI2_GET_REAL, OP_FMI2_DO_STEP,
    OP_FMI3_SET_FLOAT64, OP_FMI3_GET_FLOAT64, OP_FMI3_DO_STEP,
    OP_SHIFT, OP_FMI2_GET_DERIVATIVES, OP_FMI3_GET_DERIVATIVES, OP_LINK_SET_REAL,
    OP_FMI2_SET_DERIVATIVES, OP_STAGE, OP_UNSTAGE,
};
#define OP_WIDTH 7

/* why run_steps() returned */
enum end_reason {
    END_DONE, END_STOPPED, END_ROWS_FULL, END_BUDGET, END_FAILED, END_NON_FINITE, END_TERMINATE,
};

typedef struct {
    /* the program: ops of phase p are ops[OP_WIDTH * phase_start[p] ...
       OP_WIDTH * phase_start[p + 1]) */
    const int32_t *ops;
    const int64_t *phase_start;
    int64_t period;
    /* gathers the recorded inputs before a row is taken (copies only) */
    const int32_t *record_ops;
    int64_t n_record_ops;
    const int64_t *record_index;  /* offsets in values of the recorded signals */
    int64_t n_record;
    void *const *functions;
    void *const *instances;
    const uint32_t *vrs;  /* value references (fmi2ValueReference is unsigned int) */
    void *const *arrays;  /* the derivative links' arrays, where FMI 3.0 calls' values are */
    const double *constants;
    double *values;
    double *times;   /* by instance: where each step ends */
    int64_t n_outputs;
    double t0, h;
    int64_t k;       /* in: the first step to make; out: steps completed */
    int64_t k_end;   /* make steps k .. k_end - 1 */
    int64_t n_steps; /* of the run: the last step is recorded */
    int64_t record_every;
    double *rows;    /* room for rows_room rows of 1 + n_record values */
    int64_t rows_room;
    const volatile int32_t *stop;
    double budget_s;
    double *call_seconds;  /* NULL, or where the wall time inside FMI calls is added */
    int64_t *calls;        /* and the number of calls */
    int64_t *op_calls;     /* NULL, or a count of calls per op */
    /* out */
    int64_t rows_written;
    int64_t failed_op;  /* the op (index in ops) that failed */
    int64_t status;     /* its FMI status */
} loop_t;

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* the function and the instance of an FMI op */
#define FN(type) ((type *)L->functions[op[1]])
#define INST (L->instances[op[2]])

/* Makes the FMI call of `op` at t_k = t; returns its status (*terminate: an
   FMI 3.0 FMU asked to end the simulation). */
static int call(const loop_t *L, const int32_t *op, double t, bool *terminate) {
    double *v = L->values;
    switch (op[0]) {
    case OP_FMI2_SET_REAL:
        return FN(fmi2SetRealTYPE)(INST, L->vrs + op[3], (size_t)op[4], v + op[5]);
    case OP_FMI2_GET_REAL:
        return FN(fmi2GetRealTYPE)(INST, L->vrs + op[3], (size_t)op[4], v + op[5]);
    case OP_FMI2_DO_STEP:
        return FN(fmi2DoStepTYPE)(INST, t, L->constants[op[3]], 1);
    case OP_FMI3_SET_FLOAT64:
        return FN(fmi3SetFloat64TYPE)(INST, L->vrs + op[3], (size_t)op[4], L->arrays[op[5]],
                                      (size_t)op[6]);
    case OP_FMI3_GET_FLOAT64:
        return FN(fmi3GetFloat64TYPE)(INST, L->vrs + op[3], (size_t)op[4], L->arrays[op[5]],
                                      (size_t)op[6]);
    case OP_FMI3_DO_STEP: {
        bool event = false, early = false;
        double last_time = 0.0;
        return FN(fmi3DoStepTYPE)(INST, t, L->constants[op[3]], true, &event, terminate,
                                  &early, &last_time);
    }
    }
    return FMI_FATAL;  /* an op kind this loop does not know: the program is broken */
}

/* Makes the FMI call of a derivative link's op; returns its status. */
static int link_call(const loop_t *L, const int32_t *op) {
    void *const *a = L->arrays + op[3];
    const size_t n = (size_t)op[4];
    switch (op[0]) {
    case OP_FMI2_GET_DERIVATIVES:
        return FN(fmi2GetRealOutputDerivativesTYPE)(INST, a[0], n, a[1], a[2]);
    case OP_FMI3_GET_DERIVATIVES:
        return FN(fmi3GetOutputDerivativesTYPE)(INST, a[0], n, a[1], a[2], (size_t)op[5]);
    case OP_LINK_SET_REAL:
        return FN(fmi2SetRealTYPE)(INST, L->vrs + op[3], n, L->values + op[5]);
    case OP_FMI2_SET_DERIVATIVES:
        return FN(fmi2SetRealInputDerivativesTYPE)(INST, a[0], n, a[1], a[2]);
    }
    return FMI_FATAL;
}

/* OP_SHIFT: row r of the result is c_r + T[r][r+1] c_r+1 + ... + T[r][k] c_k,
   summed from the left (cosim/master/derivatives.py `shifted`, the same
   roundings), with c_0 the source's value and c_j its j-th derivative. */
static void shift(const loop_t *L, const int32_t *op) {
    const double *T = L->constants + op[1];
    const int32_t k = op[2], m = op[3];
    void *const *a = L->arrays + op[4];
    const int32_t *src = a[0], *dst = a[1];
    const double *d = a[2];
    double *out = a[3], *v = L->values;
    for (int32_t i = 0; i < m; i++) {
        for (int32_t r = 0; r <= k; r++) {
            double acc = r == 0 ? v[src[i]] : d[(r - 1) * m + i];
            for (int32_t j = r + 1; j <= k; j++)
                acc = acc + T[r * (k + 1) + j] * d[(j - 1) * m + i];
            if (r == 0)
                v[dst[i]] = acc;
            else
                out[(r - 1) * m + i] = acc;
        }
    }
}

/* OP_STAGE, OP_UNSTAGE: element by element between the system's values
   and a staging array. */
static void stage(const loop_t *L, const int32_t *op) {
    void *const *a = L->arrays + op[1];
    double *staging = a[0], *v = L->values;
    const int32_t *from = a[1], *to = a[2];
    if (op[0] == OP_STAGE)
        for (int32_t i = 0; i < op[2]; i++)
            staging[to[i]] = v[from[i]];
    else
        for (int32_t i = 0; i < op[2]; i++)
            v[from[i]] = staging[to[i]];
}

/* Runs ops [first, last) at t_k = t; returns END_DONE, or why it stopped
   (failed_op and status set). */
static int run_ops(loop_t *L, const int32_t *first, const int32_t *last, double t) {
    double *v = L->values;
    for (const int32_t *op = first; op < last; op += OP_WIDTH) {
        switch (op[0]) {
        case OP_COPY:
            for (int32_t i = 0; i < op[3]; i++)
                v[op[1] + i] = v[op[2] + i];
            continue;
        case OP_SET_VALUE:
            v[op[1]] = L->constants[op[2]];
            continue;
        case OP_ADD_VALUE:
            v[op[1]] += L->constants[op[2]];
            continue;
        case OP_SHIFT:
            shift(L, op);
            continue;
        case OP_STAGE:
        case OP_UNSTAGE:
            stage(L, op);
            continue;
        case OP_FMI2_GET_DERIVATIVES:
        case OP_FMI3_GET_DERIVATIVES:
        case OP_LINK_SET_REAL:
        case OP_FMI2_SET_DERIVATIVES: {
            const int st = link_call(L, op);
            if (st > FMI_WARNING) {
                L->failed_op = (op - L->ops) / OP_WIDTH;
                L->status = st;
                return END_FAILED;
            }
            continue;
        }
        }
        bool terminate = false;
        int st;
        if (L->op_calls)
            L->op_calls[(op - L->ops) / OP_WIDTH]++;
        if (L->call_seconds) {
            const double called = now();
            st = call(L, op, t, &terminate);
            *L->call_seconds += now() - called;
            ++*L->calls;
        } else {
            st = call(L, op, t, &terminate);
        }
        if (st > FMI_WARNING || terminate) {
            L->failed_op = (op - L->ops) / OP_WIDTH;
            L->status = st;
            return st > FMI_WARNING ? END_FAILED : END_TERMINATE;
        }
        if (op[0] == OP_FMI2_DO_STEP || op[0] == OP_FMI3_DO_STEP)
            L->times[op[2]] = t + L->constants[op[3]];
    }
    return END_DONE;
}

int run_steps(loop_t *L) {
    const double deadline = now() + L->budget_s;
    double *row = L->rows;
    L->rows_written = 0;
    while (L->k < L->k_end) {
        const int64_t k = L->k, k1 = k + 1;
        if (*L->stop)
            return END_STOPPED;
        const int record = k1 % L->record_every == 0 || k1 == L->n_steps;
        if (record && L->rows_written == L->rows_room)
            return END_ROWS_FULL;
        const int64_t p = k % L->period;
        /* the times as the Python loop computes them: t0 + k h */
        const double t = L->t0 + (double)k * L->h, t1 = L->t0 + (double)k1 * L->h;
        int end = run_ops(L, L->ops + OP_WIDTH * L->phase_start[p],
                          L->ops + OP_WIDTH * L->phase_start[p + 1], t);
        if (end != END_DONE)
            return end;
        for (int64_t i = 0; i < L->n_outputs; i++)
            if (!isfinite(L->values[i]))
                return END_NON_FINITE;
        L->k = k1;
        if (record) {
            run_ops(L, L->record_ops, L->record_ops + OP_WIDTH * L->n_record_ops, t1);
            row[0] = t1;
            for (int64_t i = 0; i < L->n_record; i++)
                row[1 + i] = L->values[L->record_index[i]];
            row += 1 + L->n_record;
            L->rows_written++;
        }
        /* every step: a slow step (a Python FMU, a stiff one) must not hold
           Ctrl-C, the CSV flush or the progress bar for many steps; the
           clock costs about 0.1 us against microseconds of FMI calls */
        if (L->k < L->k_end && now() > deadline)
            return END_BUDGET;
    }
    return END_DONE;
}
