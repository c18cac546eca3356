/* The step of the avis native runtime: PlantStepper's contract in C (exact held and
 * ramped step from one matrix exponential per step size, cached; outputs at the step's
 * end; the delay line with its exact sub-steps; friction forces held over sub-steps). */
#include "avis_internal.h"
#include "avis_linalg.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Python's round(x, 15): the decimal rounded at 15 places, back to the nearest double. */
static double round15(double x) {
    char buf[64];
    snprintf(buf, sizeof buf, "%.15f", x);
    return strtod(buf, NULL);
}

/* ------------------------------------------------------------------------- outputs */
static void friction_forces(avis_instance *inst, const double *x, const double *u, double *f) {
    const avis_model_data *md = inst->md;
    const int n = md->n, p = md->p, k = md->k;
    const double *Jx = FIELD(inst, F_J_X), *Ju = FIELD(inst, F_J_U),
                 *Fc = FIELD(inst, F_CONTACT_FORCE), *vs = FIELD(inst, F_CONTACT_SCALE);
    double *v = inst->velocity;
    for (int i = 0; i < k; i++) {
        double s = 0.0;
        for (int j = 0; j < n; j++) s += Jx[(size_t)i * n + j] * x[j];
        for (int j = 0; j < p; j++) s += Ju[(size_t)i * p + j] * u[j];
        v[i] = s;
    }
    int row = 0;
    for (int c = 0; c < md->n_contacts; c++) {
        const int dim = md->contact_dims[c];
        double sq = 0.0;
        for (int r = 0; r < dim; r++) sq += v[row + r] * v[row + r];
        const double speed = sqrt(sq);
        for (int r = 0; r < dim; r++)
            f[row + r] = speed > 0.0 ? -Fc[c] * tanh(speed / vs[c]) / speed * v[row + r] : 0.0;
        row += dim;
    }
}

/* Row i of M x + N u + F f, the friction forces f (inst->force) only with friction on:
 * the form of the outputs and of a (sub-)step. M has n columns, N p and F k. */
static double affine_row(const avis_instance *inst, int i, const double *M, const double *x,
                         const double *N, const double *u, const double *F, int n) {
    const int p = inst->md->p, k = inst->md->k;
    double s = 0.0;
    for (int j = 0; j < n; j++) s += M[(size_t)i * n + j] * x[j];
    for (int j = 0; j < p; j++) s += N[(size_t)i * p + j] * u[j];
    if (inst->use_friction)
        for (int j = 0; j < k; j++) s += F[(size_t)i * k + j] * inst->force[j];
    return s;
}

/* y = C x + D u + D_f f(x, u) into the output values. */
static void outputs(avis_instance *inst, const double *x, const double *u) {
    const avis_model_data *md = inst->md;
    const int n = md->n, p = md->p, q = md->q;
    double *y = inst->values + p;
    if (inst->use_friction) friction_forces(inst, x, u, inst->force);
    for (int i = 0; i < q; i++) y[i] = affine_row(inst, i, inst->C, x, inst->D, u, inst->Df, n);
}

void initial_outputs(avis_instance *inst) {
    const avis_model_data *md = inst->md;
    memcpy(inst->held, inst->values, (size_t)md->p * sizeof(double));
    if (inst->use_delay)
        for (int i = 0; i < md->n_delayed; i++) inst->held[md->delayed[i]] = 0.0;
    memset(inst->xnew, 0, (size_t)md->n * sizeof(double));
    outputs(inst, inst->xnew, inst->held);
    inst->outputs_stale = 0;
}

/* ------------------------------------------------------------------------- stepping */
static step_entry *step_matrices(avis_instance *inst, double h) {
    const avis_model_data *md = inst->md;
    const int n = md->n, p = md->p, k = md->k, N = n + p + k;
    for (int i = 0; i < N_CACHE; i++)
        if (inst->cache[i].used && inst->cache[i].h == h) return &inst->cache[i];
    step_entry *e = &inst->cache[inst->cache_next];
    inst->cache_next = (inst->cache_next + 1) % N_CACHE;
    free(e->S);
    e->S = NULL;
    if (!e->Phi) {
        e->Phi = zalloc((size_t)n * n, sizeof(double));
        e->G = zalloc((size_t)n * p, sizeof(double));
        e->Gf = zalloc((size_t)n * k, sizeof(double));
        if (!e->Phi || !e->G || !e->Gf) return NULL;
    }
    /* expm of [[A, B, B_f], [0, rate map, 0], [0, 0, 0]] h */
    double *F = inst->aug;
    memset(F, 0, (size_t)N * N * sizeof(double));
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) F[(size_t)i * N + j] = inst->A[(size_t)i * n + j] * h;
        for (int j = 0; j < p; j++) F[(size_t)i * N + n + j] = inst->B[(size_t)i * p + j] * h;
        for (int j = 0; j < k; j++) F[(size_t)i * N + n + p + j] = inst->Bf[(size_t)i * k + j] * h;
    }
    for (int r = 0; r < md->n_ramps; r++)
        F[(size_t)(n + md->ramp_position[r]) * N + n + md->ramp_rate[r]] = 1.0 * h;
    avis_expm(N, F, inst->expo, inst->expm_work, inst->ipiv);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) e->Phi[(size_t)i * n + j] = inst->expo[(size_t)i * N + j];
        for (int j = 0; j < p; j++) e->G[(size_t)i * p + j] = inst->expo[(size_t)i * N + n + j];
        for (int j = 0; j < k; j++) e->Gf[(size_t)i * k + j] = inst->expo[(size_t)i * N + n + p + j];
    }
    e->h = h;
    e->used = 1;
    avis_log(inst, AVIS_OK, "logAll", "step matrices computed for h = %.17g s", h);
    return e;
}

/* [x+; y+] = S [x; u] with S = [[Phi, G], [C Phi, C G + D end]], end = I + h rate map. */
static double *fused_matrix(avis_instance *inst, step_entry *e) {
    if (e->S) return e->S;
    const avis_model_data *md = inst->md;
    const int n = md->n, p = md->p, q = md->q, w = n + p;
    double *S = zalloc((size_t)(n + q) * w, sizeof(double));
    if (!S) return NULL;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) S[(size_t)i * w + j] = e->Phi[(size_t)i * n + j];
        for (int j = 0; j < p; j++) S[(size_t)i * w + n + j] = e->G[(size_t)i * p + j];
    }
    for (int i = 0; i < q; i++) {
        double *row = S + (size_t)(n + i) * w;
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int l = 0; l < n; l++) s += inst->C[(size_t)i * n + l] * e->Phi[(size_t)l * n + j];
            row[j] = s;
        }
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int l = 0; l < n; l++) s += inst->C[(size_t)i * n + l] * e->G[(size_t)l * p + j];
            row[n + j] = s + inst->D[(size_t)i * p + j];
        }
        for (int r = 0; r < md->n_ramps; r++)
            row[n + md->ramp_rate[r]] += e->h * inst->D[(size_t)i * p + md->ramp_position[r]];
    }
    e->S = S;
    return S;
}

int grow_history(avis_instance *inst) {
    const int nd = inst->md->n_delayed;
    const int cap = inst->hist_cap ? 2 * inst->hist_cap : 16;
    double *t = zalloc((size_t)cap, sizeof(double));
    double *v = zalloc((size_t)cap * nd, sizeof(double));
    double *len = zalloc((size_t)cap + 2, sizeof(double));
    int *src = zalloc((size_t)cap + 2, sizeof(int));
    if (!t || !v || !len || !src) {
        free(t); free(v); free(len); free(src);
        return 0;
    }
    for (int i = 0; i < inst->hist_len; i++) {  /* unroll the ring */
        const int s = (inst->hist_head + i) % inst->hist_cap;
        t[i] = inst->hist_t[s];
        memcpy(v + (size_t)i * nd, inst->hist_v + (size_t)s * nd, (size_t)nd * sizeof(double));
    }
    free(inst->hist_t); free(inst->hist_v); free(inst->piece_len); free(inst->piece_src);
    inst->hist_t = t;
    inst->hist_v = v;
    inst->piece_len = len;
    inst->piece_src = src;
    inst->hist_head = 0;
    inst->hist_cap = cap;
    return 1;
}

/* The pieces of [t, t + h] over which the delayed inputs are constant (PlantStepper.
 * _delayed_pieces); returns their number, or -1 when out of memory. */
static int delayed_pieces(avis_instance *inst, double t, double h, const double *u) {
    const avis_model_data *md = inst->md;
    const int nd = md->n_delayed;
    while (inst->hist_len && inst->hist_t[SLOT(inst, inst->hist_len - 1)] >= t) inst->hist_len--;
    if (inst->hist_len + 1 > inst->hist_cap && !grow_history(inst)) return -1;
    const int slot = SLOT(inst, inst->hist_len);
    inst->hist_t[slot] = t;
    for (int i = 0; i < nd; i++) inst->hist_v[(size_t)slot * nd + i] = u[md->delayed[i]];
    inst->hist_len++;
    const double tau = inst->delay;
    while (inst->hist_len > 1 && inst->hist_t[SLOT(inst, 1)] <= t - tau) {
        inst->hist_head = (inst->hist_head + 1) % inst->hist_cap;
        inst->hist_len--;
    }
    int count = 0;
    double start = t;
    double *len = inst->piece_len;
    int *src = inst->piece_src;
    for (int i = 0; i < inst->hist_len; i++) {
        const double seg_start = inst->hist_t[SLOT(inst, i)] + tau;
        const double seg_end = i + 1 < inst->hist_len ? inst->hist_t[SLOT(inst, i + 1)] + tau
                                                      : INFINITY;
        if (seg_end <= start) continue;
        if (seg_start > start) {  /* before the line's first entry: the empty line, 0 */
            const double end = seg_start < t + h ? seg_start : t + h;
            len[count] = end - start;
            src[count++] = -1;
            start = end;
            if (start >= t + h) break;
        }
        const double end = seg_end < t + h ? seg_end : t + h;
        if (end > start) {
            len[count] = end - start;
            src[count++] = SLOT(inst, i);
            start = end;
        }
        if (start >= t + h) break;
    }
    /* A sliver (a switching instant that misses a step end by rounding) joins its
     * neighbour so that the pieces still add up to h. */
    int merged = 0;
    double carry = 0.0;
    for (int i = 0; i < count; i++) {
        if (len[i] <= 1e-9 * h) {
            if (merged) len[merged - 1] += len[i];
            else carry += len[i];
            continue;
        }
        len[merged] = len[i] + carry;
        src[merged] = src[i];
        merged++;
        carry = 0.0;
    }
    return merged;
}

static int piecewise_step(avis_instance *inst, double t, double h) {
    const avis_model_data *md = inst->md;
    const int n = md->n, p = md->p, nd = md->n_delayed;
    double *x = inst->xu, *held = inst->held, *now = inst->now, *xn = inst->xnew;
    memcpy(x, inst->x, (size_t)n * sizeof(double));
    memcpy(held, inst->values, (size_t)p * sizeof(double));
    int count = 1;
    if (inst->use_delay) {
        count = delayed_pieces(inst, t, h, held);
        if (count < 0) return AVIS_FATAL;
    }
    double elapsed = 0.0;
    for (int piece = 0; piece < count; piece++) {
        double length = h;
        if (inst->use_delay) {
            length = inst->piece_len[piece];
            const int s = inst->piece_src[piece];
            for (int i = 0; i < nd; i++)
                held[md->delayed[i]] = s < 0 ? 0.0 : inst->hist_v[(size_t)s * nd + i];
        }
        int n_sub = 1;
        if (inst->use_friction) {
            const double ratio = ceil(length / inst->substep - 1e-9);
            n_sub = ratio > 1.0 ? (int)ratio : 1;
        }
        const double dt = round15(length / n_sub);
        step_entry *e = step_matrices(inst, dt);
        if (!e) return AVIS_FATAL;
        for (int sub = 0; sub < n_sub; sub++) {
            memcpy(now, held, (size_t)p * sizeof(double));
            for (int r = 0; r < md->n_ramps; r++)
                now[md->ramp_position[r]] = held[md->ramp_position[r]]
                                            + elapsed * held[md->ramp_rate[r]];
            if (inst->use_friction) friction_forces(inst, x, now, inst->force);
            for (int i = 0; i < n; i++) xn[i] = affine_row(inst, i, e->Phi, x, e->G, now, e->Gf, n);
            memcpy(x, xn, (size_t)n * sizeof(double));
            elapsed += dt;
        }
    }
    memcpy(inst->x, x, (size_t)n * sizeof(double));
    inst->time = t + h;
    memcpy(now, held, (size_t)p * sizeof(double));
    for (int r = 0; r < md->n_ramps; r++)
        now[md->ramp_position[r]] = held[md->ramp_position[r]] + h * held[md->ramp_rate[r]];
    outputs(inst, inst->x, now);
    return AVIS_OK;
}

int avis_do_step(avis_instance *inst, double t, double h) {
    const avis_model_data *md = inst->md;
    if (inst->mode != MODE_STEPPING) {
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "do step: the instance is not in step mode "
                 "(initialisation must end first)");
        return AVIS_ERROR;
    }
    if (!(isfinite(h) && h > 0.0) || !isfinite(t)) {
        char hs[64], ts[64];
        format_value(h, hs, sizeof hs);
        format_value(t, ts, sizeof ts);
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "do step: the step size must be positive and "
                 "finite and the time finite, got h = %s s at t = %s s", hs, ts);
        return AVIS_ERROR;
    }
    if (parameters_changed(inst) && build_model(inst, 0, "do step") != AVIS_OK) return AVIS_ERROR;
    if (inst->use_delay || inst->use_friction) return piecewise_step(inst, t, h);
    step_entry *e = step_matrices(inst, h);
    double *S = e ? fused_matrix(inst, e) : NULL;
    if (!S) return AVIS_FATAL;
    const int n = md->n, p = md->p, q = md->q, w = n + p;
    double *xu = inst->xu, *y = inst->values + p;
    memcpy(xu, inst->x, (size_t)n * sizeof(double));
    memcpy(xu + n, inst->values, (size_t)p * sizeof(double));
    for (int i = 0; i < n + q; i++) {
        const double *row = S + (size_t)i * w;
        double s = 0.0;
        for (int j = 0; j < w; j++) s += row[j] * xu[j];
        if (i < n) inst->x[i] = s;
        else y[i - n] = s;
    }
    inst->time = t + h;
    return AVIS_OK;
}
