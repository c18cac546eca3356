/* The sampled-source core (avis_source.h): the time, the outputs at that time, the modes. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avis_source.h"

enum { MODE_INSTANTIATED, MODE_INITIALISING, MODE_STEPPING, MODE_TERMINATED };

struct avis_core {  /* avis_source */
    const avis_source_data *data;
    avis_source_log_fn log;
    void *env;
    int logging;
    int mode;
    double time;
    double *values;     /* the outputs at `time` */
    double *scratch;    /* the outputs at a time being moved to */
};

#define CATEGORY_ERROR "logStatusError"

void avis_source_log(avis_source *src, int status, const char *category, const char *fmt, ...) {
    if (!src->log || (status < AVIS_SOURCE_ERROR && !src->logging)) return;
    char text[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    src->log(src->env, status, category, text);
}

int avis_source_eval(const avis_source_data *data, double t, double *out, char *why,
                     size_t why_size) {
    const double t0 = data->start_time, h = data->step, tol = data->grid_tolerance;
    const int n = data->n_samples;
    const double t_end = t0 + (double)(n - 1) * h;
    if (!isfinite(t)) {
        snprintf(why, why_size, "time %.17g s is not finite", t);
        return AVIS_SOURCE_ERROR;
    }
    const double u = (t - t0) / h;
    if (u < -tol || u > (double)(n - 1) + tol) {
        snprintf(why, why_size, "t = %.17g s is outside the record, which has %d samples from "
                 "t = %.17g s to t = %.17g s every %.17g s", t, n, t0, t_end, h);
        return AVIS_SOURCE_ERROR;
    }
    double nearest = floor(u + 0.5);
    if (nearest < 0.0) nearest = 0.0;
    if (nearest > (double)(n - 1)) nearest = (double)(n - 1);
    const int on_grid = fabs(u - nearest) <= tol;
    if (!on_grid && data->off_grid == AVIS_SOURCE_REFUSE) {
        const double below = floor(u);
        snprintf(why, why_size, "t = %.17g s is between the samples at t = %.17g s and "
                 "t = %.17g s; this FMU was built to refuse times off its grid t0 + k h "
                 "(t0 = %.17g s, h = %.17g s): use communication points on the grid",
                 t, t0 + below * h, t0 + (below + 1.0) * h, t0, h);
        return AVIS_SOURCE_ERROR;
    }
    const int k = on_grid ? (int)nearest : (int)floor(u);
    const double dt = on_grid ? 0.0 : t - (t0 + (double)k * h);
    const double *row = data->samples + (size_t)k * (size_t)data->n_columns;
    for (int i = 0; i < data->n_outputs; i++) {
        const int c = data->column[i];
        out[i] = c < 0 ? 0.0 : row[c];
    }
    if (!on_grid) {
        for (int i = 0; i < data->n_outputs; i++) {
            const int r = data->rate_of[i];
            const int c = r < 0 ? -1 : data->column[r];
            if (c >= 0) out[i] += dt * row[c];
        }
    }
    return AVIS_SOURCE_OK;
}

/* The outputs at t, or an error logged for `function` (time and outputs unchanged). */
static int move_to(avis_source *src, double t, const char *function) {
    char why[512];
    if (avis_source_eval(src->data, t, src->scratch, why, sizeof why) != AVIS_SOURCE_OK) {
        avis_source_log(src, AVIS_SOURCE_ERROR, CATEGORY_ERROR, "%s: %s", function, why);
        return AVIS_SOURCE_ERROR;
    }
    memcpy(src->values, src->scratch, (size_t)src->data->n_outputs * sizeof(double));
    src->time = t;
    return AVIS_SOURCE_OK;
}

/* AVIS_SOURCE_OK in `mode`; else an error saying `why`. */
static int require_mode(avis_source *src, int mode, const char *why) {
    if (src->mode == mode) return AVIS_SOURCE_OK;
    avis_source_log(src, AVIS_SOURCE_ERROR, CATEGORY_ERROR, "%s", why);
    return AVIS_SOURCE_ERROR;
}

avis_source *avis_source_new(const avis_source_data *data, avis_source_log_fn log, void *env) {
    avis_source *src = calloc(1, sizeof *src);
    if (!src) return NULL;
    src->values = calloc((size_t)data->n_outputs + 1, sizeof(double));
    src->scratch = calloc((size_t)data->n_outputs + 1, sizeof(double));
    if (!src->values || !src->scratch) {
        free(src->values);
        free(src->scratch);
        free(src);
        return NULL;
    }
    src->data = data;
    src->log = log;
    src->env = env;
    if (avis_source_reset(src) != AVIS_SOURCE_OK) {
        avis_source_free(src);
        return NULL;
    }
    return src;
}

void avis_source_free(avis_source *src) {
    if (!src) return;
    free(src->values);
    free(src->scratch);
    free(src);
}

void avis_source_set_logging(avis_source *src, int on) { src->logging = on; }

int avis_source_reset(avis_source *src) {
    src->mode = MODE_INSTANTIATED;
    return move_to(src, src->data->start_time, "reset");
}

int avis_source_set_start_time(avis_source *src, double t) {
    if (require_mode(src, MODE_INSTANTIATED, "setup experiment: only before initialisation"))
        return AVIS_SOURCE_ERROR;
    return move_to(src, t, "setup experiment (start time)");
}

int avis_source_enter_initialization(avis_source *src) {
    if (require_mode(src, MODE_INSTANTIATED, "enter initialisation: the instance was "
                     "initialised already (reset it first)"))
        return AVIS_SOURCE_ERROR;
    src->mode = MODE_INITIALISING;
    return AVIS_SOURCE_OK;
}

int avis_source_exit_initialization(avis_source *src) {
    if (require_mode(src, MODE_INITIALISING, "exit initialisation: not in initialisation mode"))
        return AVIS_SOURCE_ERROR;
    src->mode = MODE_STEPPING;
    return AVIS_SOURCE_OK;
}

int avis_source_do_step(avis_source *src, double t, double h) {
    if (require_mode(src, MODE_STEPPING, "do step: the instance is not in step mode "
                     "(initialisation must end first)"))
        return AVIS_SOURCE_ERROR;
    if (!(isfinite(h) && h > 0.0) || !isfinite(t)) {
        avis_source_log(src, AVIS_SOURCE_ERROR, CATEGORY_ERROR, "do step: the step size must "
                        "be positive and finite and the time finite, got h = %.17g s at "
                        "t = %.17g s", h, t);
        return AVIS_SOURCE_ERROR;
    }
    /* FMI: a step starts where the last one ended. Hosts that keep time in integer
     * nanoseconds (libcosim) differ from t + h by rounding: that much is accepted. */
    const double slack = src->data->grid_tolerance * src->data->step + 1e-15 * fabs(src->time);
    if (fabs(t - src->time) > slack) {
        avis_source_log(src, AVIS_SOURCE_ERROR, CATEGORY_ERROR, "do step: the step starts at "
                        "t = %.17g s, but the last one ended at t = %.17g s", t, src->time);
        return AVIS_SOURCE_ERROR;
    }
    return move_to(src, t + h, "do step");
}

int avis_source_terminate(avis_source *src) {
    src->mode = MODE_TERMINATED;
    return AVIS_SOURCE_OK;
}

int avis_source_get(avis_source *src, const unsigned *vr, size_t n, double *out) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (unsigned)src->data->n_outputs) {
            avis_source_log(src, AVIS_SOURCE_ERROR, CATEGORY_ERROR, "get: no variable has the "
                            "value reference %u (outputs 0..%d)", vr[i],
                            src->data->n_outputs - 1);
            return AVIS_SOURCE_ERROR;
        }
        out[i] = src->mode < MODE_STEPPING && src->data->initialization == AVIS_SOURCE_INIT_ZERO
                     ? 0.0 : src->values[vr[i]];
    }
    return AVIS_SOURCE_OK;
}

double avis_source_time(const avis_source *src) { return src->time; }
