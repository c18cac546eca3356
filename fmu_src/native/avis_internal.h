/* Internal to the avis native runtime (avis_model.c, avis_step.c, avis_state.c): the
 * instance, its step-matrix cache and state, and the functions the three files share.
 * Nothing here is exported from an FMU's binary (compiled with hidden visibility). */
#ifndef AVIS_INTERNAL_H
#define AVIS_INTERNAL_H

#include <stddef.h>

#include "avis_model.h"

#define N_CACHE 16
#define CATEGORY_ERROR "logStatusError"

enum { MODE_INSTANTIATED = 0, MODE_INITIALISING = 1, MODE_STEPPING = 2, MODE_TERMINATED = 3 };

typedef struct {
    double h;
    int used;
    double *Phi, *G, *Gf;   /* n x n, n x p, n x k */
    double *S;              /* (n + q) x (n + p): the fused step and outputs, or NULL */
} step_entry;

struct avis_core {  /* avis_instance */
    const avis_model_data *md;
    avis_log_fn log;
    void *env;
    char *name;
    int logging;
    int mode;
    double start_time;
    double *values;          /* by value reference */
    double *built;           /* parameter values of the current model */
    int has_model, outputs_stale;
    /* the descriptor and its realisation */
    double *X;
    double *A, *B, *Bf, *C, *D, *Df;
    int use_delay, use_friction;
    double delay, substep;
    /* state */
    double *x;
    double time;
    int hist_len, hist_cap, hist_head;
    double *hist_t, *hist_v;
    /* delay pieces of one step */
    double *piece_len;
    int *piece_src;          /* history slot, or -1 for the empty line (zeros) */
    /* step matrices */
    step_entry cache[N_CACHE];
    int cache_next;
    /* work space */
    double *aug, *expo, *expm_work, *work, *xu, *held, *now, *xnew, *force, *velocity;
    int *ipiv;
};

struct avis_state {
    int mode, has_model, hist_len;
    double time;
    double *x, *values, *built, *hist_t, *hist_v;
};

#define FIELD(inst, f) ((inst)->X + (inst)->md->field_offset[f])
#define SLOT(inst, i) (((inst)->hist_head + (i)) % (inst)->hist_cap)

void *zalloc(size_t count, size_t size);
void format_value(double v, char *buf, size_t size);
void clear_cache(avis_instance *inst);
void clear_history(avis_instance *inst);
int grow_history(avis_instance *inst);
int build_model(avis_instance *inst, int quiet, const char *fn);
int parameters_changed(const avis_instance *inst);
void initial_outputs(avis_instance *inst);

#endif
