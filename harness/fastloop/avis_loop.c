/* The fixed-step stepping loop of the avis co-simulation master, in C.
 *
 * avis.harness.fast_loop compiles this file with the system C compiler at first use, loads
 * it with ctypes and calls avis_loop_run for a chunk of steps at a time. It makes exactly
 * the FMI calls of the Python loop in avis.harness.master (same order, same arguments, the
 * same conversions between the master's float64 values and each FMI type), so the results
 * are the same bit for bit; Python keeps everything around the loop: the final row, error
 * messages, stop requests, progress and Ctrl-C.
 *
 * One step k, from t = t0 + k*h (never an accumulated sum):
 *   1. the external input values of row k into z;
 *   2. the divergence rule: every monitored value finite and |v| <= its limit;
 *   3. Jacobi: every FMU's inputs from z, the row of t_k if it is recorded, then per FMU
 *      one batched set per type, doStep, one batched get per type;
 *      Gauss-Seidel: the recorded outputs, then per FMU in order its inputs from z and its
 *      step, then the recorded inputs.
 * It stops at the step where an FMI call returns worse than fmi2Warning, the rule trips or
 * an FMU asks to stop, and says so in AvisState.
 *
 * The FMI functions are called through pointer types whose array arguments are void *:
 * every FMI array argument is a data pointer, passed alike on every platform avis runs on.
 */

#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AVIS_LOOP_ABI 1

/* element types of the typed buffers (the master's values are float64) */
enum { T_FLOAT64, T_FLOAT32, T_INT8, T_UINT8, T_INT16, T_UINT16, T_INT32, T_UINT32,
       T_INT64, T_UINT64, T_BOOL };

/* what avis_loop_run says when it returns */
enum { EVENT_CHUNK = 0, EVENT_DIVERGED = 1, EVENT_FAILED = 2, EVENT_TERMINATED = 3 };

/* AvisState.call when an FMI call failed: a set (0..), a get (CALL_GET + i), doStep */
#define CALL_DO_STEP (-1)
#define CALL_GET 100000

#define FMI2_LAST_SUCCESSFUL_TIME 2
#define FMI2_TERMINATED 3

typedef void (*AvisFunction)(void); /* any FMI function; cast to its type to call */
typedef int (*Fmi2ArrayCall)(void *, const uint32_t *, size_t, void *);
typedef int (*Fmi3ArrayCall)(void *, const uint32_t *, size_t, void *, size_t);
typedef int (*Fmi2DoStep)(void *, double, double, int);
typedef int (*Fmi3DoStep)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*Fmi2BooleanStatus)(void *, int, int *);
typedef int (*Fmi2RealStatus)(void *, int, double *);

typedef struct {
    AvisFunction function;   /* fmi2SetReal, fmi3GetInt32, ... */
    const uint32_t *vrs;     /* value references */
    size_t n;
    int32_t type;            /* T_... */
    double *values;          /* the n values in the master's array z */
    void *buffer;            /* typed buffer of n elements; NULL for float64 (in place) */
} AvisCall;

typedef struct {
    int32_t fmi;             /* 2 or 3 */
    int32_t n_sets;
    int32_t n_gets;
    int32_t n_inputs;
    void *component;
    AvisFunction do_step;
    AvisFunction get_boolean_status; /* FMI 2, may be NULL */
    AvisFunction get_real_status;    /* FMI 2, may be NULL */
    AvisCall *sets;
    AvisCall *gets;
    const intptr_t *input_source; /* z index of each input's value */
    double *input_values;         /* where the inputs' values go in z */
    /* fmi3DoStep's out-arguments, kept from step to step like the Python stepper's */
    bool event;
    bool terminate;
    bool early;
    double last;
} AvisSlot;

typedef struct {
    double *z;
    AvisSlot *slots;         /* in stepping order */
    int32_t n_slots;
    int32_t jacobi;
    double t0;
    double h;
    double last_step;
    int64_t n_steps;
    int32_t n_external;
    int32_t check;           /* divergence rule enabled */
    const double *const *external_values; /* per external input: rows of `width` values */
    const int64_t *external_width;
    const int64_t *external_offset;       /* its first slot in z */
    int64_t n_monitored;     /* z[0 .. n_monitored) are checked */
    const double *limits;
    double *rows;            /* recorded rows, n_columns each */
    double *row_time;
    int64_t n_columns;
    int64_t n_pre;           /* columns known before the FMUs step */
    int64_t n_post;          /* inputs, known once they are set */
    const intptr_t *pre_index;
    const intptr_t *post_index;
    int64_t decimation;
} AvisRun;

typedef struct {
    int64_t k;               /* in: first step to run; out: the step of the event */
    int64_t n_rows;
    int64_t next_record;
    int32_t event;
    int32_t slot;            /* EVENT_FAILED: which slot, which call, its status */
    int32_t call;
    int32_t status;
    int32_t *terminated;     /* per slot: asked to stop in step k */
    int32_t *has_last_time;  /* per slot: last_time is known */
    double *last_time;
} AvisState;

int avis_loop_abi(void) { return AVIS_LOOP_ABI; }

static void to_buffer(const AvisCall *c) {
    const double *v = c->values;
    size_t i;
    switch (c->type) {
    case T_FLOAT32: for (i = 0; i < c->n; i++) ((float *)c->buffer)[i] = (float)v[i]; break;
    case T_INT8: for (i = 0; i < c->n; i++) ((int8_t *)c->buffer)[i] = (int8_t)v[i]; break;
    case T_UINT8: for (i = 0; i < c->n; i++) ((uint8_t *)c->buffer)[i] = (uint8_t)v[i]; break;
    case T_INT16: for (i = 0; i < c->n; i++) ((int16_t *)c->buffer)[i] = (int16_t)v[i]; break;
    case T_UINT16: for (i = 0; i < c->n; i++) ((uint16_t *)c->buffer)[i] = (uint16_t)v[i]; break;
    case T_INT32: for (i = 0; i < c->n; i++) ((int32_t *)c->buffer)[i] = (int32_t)v[i]; break;
    case T_UINT32: for (i = 0; i < c->n; i++) ((uint32_t *)c->buffer)[i] = (uint32_t)v[i]; break;
    case T_INT64: for (i = 0; i < c->n; i++) ((int64_t *)c->buffer)[i] = (int64_t)v[i]; break;
    case T_UINT64: for (i = 0; i < c->n; i++) ((uint64_t *)c->buffer)[i] = (uint64_t)v[i]; break;
    case T_BOOL: for (i = 0; i < c->n; i++) ((bool *)c->buffer)[i] = (bool)v[i]; break;
    default: break;
    }
}

static void from_buffer(const AvisCall *c) {
    double *v = c->values;
    size_t i;
    switch (c->type) {
    case T_FLOAT32: for (i = 0; i < c->n; i++) v[i] = ((float *)c->buffer)[i]; break;
    case T_INT8: for (i = 0; i < c->n; i++) v[i] = ((int8_t *)c->buffer)[i]; break;
    case T_UINT8: for (i = 0; i < c->n; i++) v[i] = ((uint8_t *)c->buffer)[i]; break;
    case T_INT16: for (i = 0; i < c->n; i++) v[i] = ((int16_t *)c->buffer)[i]; break;
    case T_UINT16: for (i = 0; i < c->n; i++) v[i] = ((uint16_t *)c->buffer)[i]; break;
    case T_INT32: for (i = 0; i < c->n; i++) v[i] = ((int32_t *)c->buffer)[i]; break;
    case T_UINT32: for (i = 0; i < c->n; i++) v[i] = ((uint32_t *)c->buffer)[i]; break;
    case T_INT64: for (i = 0; i < c->n; i++) v[i] = (double)((int64_t *)c->buffer)[i]; break;
    case T_UINT64: for (i = 0; i < c->n; i++) v[i] = (double)((uint64_t *)c->buffer)[i]; break;
    case T_BOOL: for (i = 0; i < c->n; i++) v[i] = ((bool *)c->buffer)[i] ? 1.0 : 0.0; break;
    default: break;
    }
}

static int array_call(const AvisSlot *s, const AvisCall *c) {
    void *values = c->buffer != NULL ? c->buffer : (void *)c->values;
    if (s->fmi == 2)
        return ((Fmi2ArrayCall)c->function)(s->component, c->vrs, c->n, values);
    return ((Fmi3ArrayCall)c->function)(s->component, c->vrs, c->n, values, c->n);
}

static int failed(AvisState *st, int32_t slot, int32_t call, int status) {
    st->event = EVENT_FAILED;
    st->slot = slot;
    st->call = call;
    st->status = status;
    return -1;
}

static int read_outputs(const AvisSlot *s, int32_t index, AvisState *st) {
    int32_t i;
    for (i = 0; i < s->n_gets; i++) {
        const AvisCall *c = &s->gets[i];
        int status = array_call(s, c);
        if (status > 1) return failed(st, index, CALL_GET + i, status);
        if (c->buffer != NULL) from_buffer(c);
    }
    return 0;
}

/* One FMU's step: 0 done, 1 it asked to stop (outputs read), -1 a call failed. */
static int step_slot(AvisSlot *s, int32_t index, double t, double hk, AvisState *st) {
    int32_t i;
    int status;
    for (i = 0; i < s->n_sets; i++) {
        const AvisCall *c = &s->sets[i];
        if (c->buffer != NULL) to_buffer(c);
        status = array_call(s, c);
        if (status > 1) return failed(st, index, i, status);
    }
    if (s->fmi == 2) {
        status = ((Fmi2DoStep)s->do_step)(s->component, t, hk, 1);
        if (status > 1) {
            /* fmi2Discard: a request to stop if fmi2Terminated says so (FMI 2.0, 4.2.3) */
            if (status == 2 && s->get_boolean_status != NULL) {
                int terminated = 0;
                int asked = ((Fmi2BooleanStatus)s->get_boolean_status)(
                    s->component, FMI2_TERMINATED, &terminated);
                if (asked <= 1 && terminated) {
                    double last = 0.0;
                    if (s->get_real_status != NULL
                        && ((Fmi2RealStatus)s->get_real_status)(
                            s->component, FMI2_LAST_SUCCESSFUL_TIME, &last) <= 1) {
                        st->has_last_time[index] = 1;
                        st->last_time[index] = last;
                    }
                    if (read_outputs(s, index, st) < 0) return -1;
                    return 1;
                }
            }
            return failed(st, index, CALL_DO_STEP, status);
        }
        return read_outputs(s, index, st);
    }
    status = ((Fmi3DoStep)s->do_step)(s->component, t, hk, true, &s->event, &s->terminate,
                                      &s->early, &s->last);
    if (status > 1) return failed(st, index, CALL_DO_STEP, status);
    if (read_outputs(s, index, st) < 0) return -1;
    if (s->terminate) {
        st->has_last_time[index] = 1;
        st->last_time[index] = s->last;
        return 1;
    }
    return 0;
}

static void gather_inputs(const AvisRun *r, const AvisSlot *s) {
    int32_t i;
    for (i = 0; i < s->n_inputs; i++) s->input_values[i] = r->z[s->input_source[i]];
}

static void record(const AvisRun *r, const intptr_t *index, int64_t n, double *row) {
    int64_t j;
    for (j = 0; j < n; j++) row[j] = r->z[index[j]];
}

/* Steps st->k .. k_stop - 1 (or until an event); returns st->event. */
int avis_loop_run(const AvisRun *r, AvisState *st, int64_t k_stop) {
    double *z = r->z;
    int64_t k;
    for (k = st->k; k < k_stop; k++) {
        const double t = r->t0 + (double)k * r->h;
        const double hk = k < r->n_steps - 1 ? r->h : r->last_step;
        int32_t i;
        int stopping = 0;
        const int recording = k == st->next_record;
        double *row = r->rows + st->n_rows * r->n_columns;
        st->k = k;
        for (i = 0; i < r->n_external; i++) {
            const int64_t width = r->external_width[i];
            const double *values = r->external_values[i] + k * width;
            int64_t j;
            for (j = 0; j < width; j++) z[r->external_offset[i] + j] = values[j];
        }
        if (r->check) {
            int64_t j;
            for (j = 0; j < r->n_monitored; j++)
                if (!(fabs(z[j]) <= r->limits[j])) {
                    st->event = EVENT_DIVERGED;
                    return st->event;
                }
        }
        if (r->jacobi) {
            for (i = 0; i < r->n_slots; i++) gather_inputs(r, &r->slots[i]);
            if (recording) {
                r->row_time[st->n_rows] = t;
                record(r, r->pre_index, r->n_pre, row);
                record(r, r->post_index, r->n_post, row + r->n_pre);
                st->n_rows++;
                st->next_record += r->decimation;
            }
            for (i = 0; i < r->n_slots; i++) {
                const int done = step_slot(&r->slots[i], i, t, hk, st);
                if (done < 0) return st->event;
                if (done == 1) st->terminated[i] = stopping = 1;
            }
        } else {
            if (recording) {
                r->row_time[st->n_rows] = t;
                record(r, r->pre_index, r->n_pre, row);
            }
            for (i = 0; i < r->n_slots; i++) {
                int done;
                gather_inputs(r, &r->slots[i]);
                done = step_slot(&r->slots[i], i, t, hk, st);
                if (done < 0) return st->event;
                if (done == 1) st->terminated[i] = stopping = 1;
            }
            if (recording) {
                record(r, r->post_index, r->n_post, row + r->n_pre);
                st->n_rows++;
                st->next_record += r->decimation;
            }
        }
        if (stopping) {
            st->event = EVENT_TERMINATED;
            return st->event;
        }
    }
    st->k = k_stop;
    st->event = EVENT_CHUNK;
    return st->event;
}
