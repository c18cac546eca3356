/* The model core of the avis native FMUs (see avis_model.h for the contract): life cycle,
 * parameters and the model they make, values. avis_step.c steps it, avis_state.c saves
 * and restores it.
 *
 * Every rule here mirrors one in the Python physics core, which the tests hold this code
 * to: the parameter checks of PlantInterface.model, Descriptor.to_state_space for the
 * elimination, PlantStepper for the step, the delay line and the friction sub-steps.
 */
#include "avis_internal.h"
#include "avis_linalg.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------------- helpers */
void *zalloc(size_t count, size_t size) {
    return calloc(count ? count : 1, size ? size : 1);
}

/* A double as Python's repr writes it (shortest round trip, a '.0' on integers). */
void format_value(double v, char *buf, size_t size) {
    if (isnan(v)) { snprintf(buf, size, "nan"); return; }
    if (isinf(v)) { snprintf(buf, size, v > 0 ? "inf" : "-inf"); return; }
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(buf, size, "%.*g", digits, v);
        if (strtod(buf, NULL) == v) break;
    }
    if (!strpbrk(buf, ".eEn")) {
        size_t len = strlen(buf);
        if (len + 3 <= size) memcpy(buf + len, ".0", 3);
    }
}

/* printf into a new string of whatever length it takes (NULL: out of memory). */
static char *vformat(const char *fmt, va_list args) {
    va_list again;
    va_copy(again, args);
    const int len = vsnprintf(NULL, 0, fmt, args);
    char *text = len < 0 ? NULL : malloc((size_t)len + 1);
    if (text) vsnprintf(text, (size_t)len + 1, fmt, again);
    va_end(again);
    return text;
}

void avis_log(avis_instance *inst, int status, const char *category, const char *fmt, ...) {
    if (!inst || !inst->log) return;
    if (status < AVIS_ERROR && !inst->logging) return;
    va_list args;
    va_start(args, fmt);
    char *text = vformat(fmt, args);
    va_end(args);
    inst->log(inst->env, status, category, text ? text : "(out of memory for the message)");
    free(text);
}

/* A growing text buffer for messages that list every problem. */
typedef struct { char *text; size_t len, cap; } text_buf;

static void text_add(text_buf *t, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    char *piece = vformat(fmt, args);
    va_end(args);
    if (!piece) return;
    const size_t len = strlen(piece);
    if (t->len + len + 1 > t->cap) {
        size_t cap = 2 * (t->cap + len + 64);
        char *grown = realloc(t->text, cap);
        if (!grown) { free(piece); return; }
        t->text = grown;
        t->cap = cap;
    }
    memcpy(t->text + t->len, piece, len + 1);
    t->len += len;
    free(piece);
}

/* ------------------------------------------------------------------------- life cycle */
void clear_cache(avis_instance *inst) {
    for (int i = 0; i < N_CACHE; i++) {
        step_entry *e = &inst->cache[i];
        free(e->Phi); free(e->G); free(e->Gf); free(e->S);
        memset(e, 0, sizeof *e);
    }
    inst->cache_next = 0;
}

void clear_history(avis_instance *inst) {
    inst->hist_len = 0;
    inst->hist_head = 0;
}

int build_model(avis_instance *inst, int quiet, const char *fn);
void initial_outputs(avis_instance *inst);

avis_instance *avis_new(const avis_model_data *md, avis_log_fn log, void *env,
                        const char *instance_name) {
    avis_instance *inst = zalloc(1, sizeof *inst);
    if (!inst) return NULL;
    const int n = md->n, m = md->m, p = md->p, q = md->q, k = md->k, N = n + p + k;
    /* work: the elimination (m (m + N)), the division by E (n (n + N)), the checks */
    size_t work = (size_t)m * (m + N) > (size_t)n * (n + N) ? (size_t)m * (m + N)
                                                             : (size_t)n * (n + N);
    for (int c = 0; c < md->n_checks; c++) {
        const size_t need = 2 * (size_t)md->checks[c].n * md->checks[c].n;
        if (need > work) work = need;
    }
    const int big = (n > m ? n : m) + N;
    inst->md = md;
    inst->log = log;
    inst->env = env;
    const char *nm = instance_name ? instance_name : "";
    inst->name = zalloc(strlen(nm) + 1, 1);
    if (inst->name) memcpy(inst->name, nm, strlen(nm) + 1);
    inst->values = zalloc((size_t)md->n_variables, sizeof(double));
    inst->built = zalloc((size_t)md->n_params, sizeof(double));
    inst->X = zalloc((size_t)md->n_numeric, sizeof(double));
    inst->A = zalloc((size_t)n * n, sizeof(double));
    inst->B = zalloc((size_t)n * p, sizeof(double));
    inst->Bf = zalloc((size_t)n * k, sizeof(double));
    inst->C = zalloc((size_t)q * n, sizeof(double));
    inst->D = zalloc((size_t)q * p, sizeof(double));
    inst->Df = zalloc((size_t)q * k, sizeof(double));
    inst->x = zalloc((size_t)n, sizeof(double));
    inst->aug = zalloc((size_t)N * N, sizeof(double));
    inst->expo = zalloc((size_t)N * N, sizeof(double));
    inst->expm_work = zalloc(9 * (size_t)N * N + 2 * (size_t)N, sizeof(double));
    inst->work = zalloc(work + 16, sizeof(double));
    inst->ipiv = zalloc((size_t)big, sizeof(int));
    inst->xu = zalloc((size_t)(n + p + q), sizeof(double));
    inst->held = zalloc((size_t)p, sizeof(double));
    inst->now = zalloc((size_t)p, sizeof(double));
    inst->xnew = zalloc((size_t)n, sizeof(double));
    inst->force = zalloc((size_t)k, sizeof(double));
    inst->velocity = zalloc((size_t)k, sizeof(double));
    if (!inst->name || !inst->values || !inst->built || !inst->X || !inst->A || !inst->B
        || !inst->Bf || !inst->C || !inst->D || !inst->Df || !inst->x || !inst->aug
        || !inst->expo || !inst->expm_work || !inst->work || !inst->ipiv || !inst->xu
        || !inst->held || !inst->now || !inst->xnew || !inst->force || !inst->velocity) {
        avis_free(inst);
        return NULL;
    }
    avis_reset(inst);
    if (!inst->has_model) {
        build_model(inst, 0, "instantiate");  /* logs why the start values do not build */
        avis_free(inst);
        return NULL;
    }
    return inst;
}

void avis_free(avis_instance *inst) {
    if (!inst) return;
    clear_cache(inst);
    free(inst->name); free(inst->values); free(inst->built); free(inst->X);
    free(inst->A); free(inst->B); free(inst->Bf); free(inst->C); free(inst->D); free(inst->Df);
    free(inst->x); free(inst->hist_t); free(inst->hist_v); free(inst->piece_len);
    free(inst->piece_src); free(inst->aug); free(inst->expo); free(inst->expm_work);
    free(inst->work); free(inst->ipiv); free(inst->xu); free(inst->held); free(inst->now);
    free(inst->xnew); free(inst->force); free(inst->velocity);
    free(inst);
}

void avis_reset(avis_instance *inst) {
    const avis_model_data *md = inst->md;
    memcpy(inst->values, md->start, (size_t)md->n_variables * sizeof(double));
    memset(inst->x, 0, (size_t)md->n * sizeof(double));
    inst->time = inst->start_time = 0.0;
    clear_history(inst);
    inst->mode = MODE_INSTANTIATED;
    inst->has_model = 0;
    if (build_model(inst, 1, "reset") == AVIS_OK) initial_outputs(inst);
}

void avis_set_logging(avis_instance *inst, int on) { inst->logging = on; }
double avis_time(const avis_instance *inst) { return inst->time; }
const char *avis_instance_name(const avis_instance *inst) { return inst->name; }

void avis_set_start_time(avis_instance *inst, double t) {
    inst->start_time = t;
    inst->time = t;
}

/* ------------------------------------------------------------------------- the model */
static const double *params_of(const avis_instance *inst) {
    return inst->values + inst->md->p + inst->md->q;
}

static void apply_sensitivity(const avis_sensitivity *s, const double *delta, int n_params,
                              double *target) {
    for (int j = 0; j < n_params; j++) {
        const double d = delta[j];
        if (d == 0.0) continue;
        for (int e = s->start[j]; e < s->start[j + 1]; e++) target[s->index[e]] += d * s->value[e];
    }
}

/* Every parameter's rule; returns the number of problems (each appended to msg). */
static int check_parameters(const avis_instance *inst, text_buf *msg) {
    const avis_model_data *md = inst->md;
    const double *par = params_of(inst);
    int problems = 0;
    for (int j = 0; j < md->n_params; j++) {
        const double v = par[j];
        const char *name = md->names[md->p + md->q + j];
        char shown[64];
        format_value(v, shown, sizeof shown);
        const char *why = NULL;
        char range[256] = "";
        if (!isnan(md->off_value[j]) && v == md->off_value[j] && md->value_problem[j]) {
            text_add(msg, "%sparameter %s = %s: %s", problems ? "; " : "", name, shown,
                     md->value_problem[j]);
            problems++;
            continue;
        }
        if (!isfinite(v)) why = "is not a finite number";
        else if (md->rule[j] == AVIS_RULE_POSITIVE && !(v > 0.0)) why = "must be positive and finite";
        else if (md->rule[j] == AVIS_RULE_NON_NEGATIVE && !(v >= 0.0))
            why = "must be non-negative and finite";
        else if (!isnan(md->off_value[j]) && v == md->off_value[j]) {
            why = NULL;  /* an effect's off value is accepted outside its bounds */
        } else if (!(v >= md->lower[j] && v <= md->upper[j])) {
            char lo[64], hi[64], off[64];
            format_value(md->lower[j], lo, sizeof lo);
            format_value(md->upper[j], hi, sizeof hi);
            if (!isnan(md->off_value[j])) {
                format_value(md->off_value[j], off, sizeof off);
                snprintf(range, sizeof range, "is outside the bounds [%s, %s] (or %s for off)",
                         lo, hi, off);
            } else {
                snprintf(range, sizeof range, "is outside the bounds [%s, %s]", lo, hi);
            }
            why = range;
        }
        if (why) {
            text_add(msg, "%sparameter %s = %s is not physical: %s, got %s", problems ? "; " : "",
                     name, shown, why, shown);
            problems++;
        }
    }
    return problems;
}

/* The symmetric checks (e.g. the stiffness matrix) for the parameters as set. */
static int check_matrices(avis_instance *inst, const double *delta, text_buf *msg) {
    const avis_model_data *md = inst->md;
    int problems = 0;
    for (int c = 0; c < md->n_checks; c++) {
        const avis_check *chk = &md->checks[c];
        const size_t nn = (size_t)chk->n * chk->n;
        double *K = inst->work, *work = inst->work + nn;
        memcpy(K, chk->nominal, nn * sizeof(double));
        apply_sensitivity(&chk->sensitivity, delta, md->n_params, K);
        double lo, hi;
        avis_sym_eig_range(chk->n, K, work, &lo, &hi);
        if (!(lo > 1e-9 * (hi > 1.0 ? hi : 1.0))) {
            text_add(msg, "%s%s", problems ? "; " : "", chk->message);
            problems++;
        }
    }
    return problems;
}

/* D_out = D_in - Acoef S (rows r, cols c; Acoef r x m, S m x ld with the block at col0). */
static void subtract_product(int r, int m, int c, const double *Acoef, const double *S, int ld,
                             int col0, const double *Din, double *Dout) {
    for (int i = 0; i < r; i++) {
        for (int j = 0; j < c; j++) {
            double s = Din[(size_t)i * c + j];
            for (int l = 0; l < m; l++) s -= Acoef[(size_t)i * m + l] * S[(size_t)l * ld + col0 + j];
            Dout[(size_t)i * c + j] = s;
        }
    }
}

int build_model(avis_instance *inst, int quiet, const char *fn) {
    const avis_model_data *md = inst->md;
    const int n = md->n, m = md->m, p = md->p, q = md->q, k = md->k;
    text_buf msg = {0};
    int status = AVIS_OK;
    const double *par = params_of(inst);
    double *delta = zalloc((size_t)md->n_params, sizeof(double));
    if (!delta) return AVIS_FATAL;
    if (check_parameters(inst, &msg)) {
        status = AVIS_ERROR;
        goto done;
    }
    for (int j = 0; j < md->n_params; j++) delta[j] = par[j] - md->start[p + q + j];
    if (check_matrices(inst, delta, &msg)) {
        status = AVIS_ERROR;
        goto done;
    }
    memcpy(inst->X, md->numeric, (size_t)md->n_numeric * sizeof(double));
    apply_sensitivity(&md->sensitivity, delta, md->n_params, inst->X);

    /* Eliminate the algebraic variables: S = A_aa^-1 [A_ax, B_a, F_a]. */
    const double *Axx = FIELD(inst, F_A_XX), *Axa = FIELD(inst, F_A_XA), *Aax = FIELD(inst, F_A_AX),
                 *Aaa = FIELD(inst, F_A_AA), *Bx = FIELD(inst, F_B_X), *Ba = FIELD(inst, F_B_A),
                 *Fx = FIELD(inst, F_F_X), *Fa = FIELD(inst, F_F_A), *Cx = FIELD(inst, F_C_X),
                 *Ca = FIELD(inst, F_C_A), *Dd = FIELD(inst, F_D), *Fy = FIELD(inst, F_F_Y),
                 *E = FIELD(inst, F_E);
    if (m) {
        const int w = n + p + k;
        double *LU = inst->work, *S = inst->work + (size_t)m * m;
        memcpy(LU, Aaa, (size_t)m * m * sizeof(double));
        int bad = avis_lu_factor(m, LU, inst->ipiv);
        if (bad >= 0) {
            text_add(&msg, "the model's algebraic equations are singular for these parameter "
                           "values (no unique value of %s)", md->algebraic_names[bad]);
            status = AVIS_ERROR;
            goto done;
        }
        for (int i = 0; i < m; i++) {
            for (int j = 0; j < n; j++) S[(size_t)i * w + j] = Aax[(size_t)i * n + j];
            for (int j = 0; j < p; j++) S[(size_t)i * w + n + j] = Ba[(size_t)i * p + j];
            for (int j = 0; j < k; j++) S[(size_t)i * w + n + p + j] = Fa[(size_t)i * k + j];
        }
        avis_lu_solve(m, LU, inst->ipiv, S, w);
        subtract_product(n, m, n, Axa, S, w, 0, Axx, inst->A);
        subtract_product(n, m, p, Axa, S, w, n, Bx, inst->B);
        subtract_product(n, m, k, Axa, S, w, n + p, Fx, inst->Bf);
        subtract_product(q, m, n, Ca, S, w, 0, Cx, inst->C);
        subtract_product(q, m, p, Ca, S, w, n, Dd, inst->D);
        subtract_product(q, m, k, Ca, S, w, n + p, Fy, inst->Df);
    } else {
        memcpy(inst->A, Axx, (size_t)n * n * sizeof(double));
        memcpy(inst->B, Bx, (size_t)n * p * sizeof(double));
        memcpy(inst->Bf, Fx, (size_t)n * k * sizeof(double));
        memcpy(inst->C, Cx, (size_t)q * n * sizeof(double));
        memcpy(inst->D, Dd, (size_t)q * p * sizeof(double));
        memcpy(inst->Df, Fy, (size_t)q * k * sizeof(double));
    }
    int identity = 1;
    for (int i = 0; i < n && identity; i++)
        for (int j = 0; j < n; j++)
            if (E[(size_t)i * n + j] != (i == j ? 1.0 : 0.0)) { identity = 0; break; }
    if (!identity) {
        const int w = n + p + k;
        double *LU = inst->work, *R = inst->work + (size_t)n * n;
        memcpy(LU, E, (size_t)n * n * sizeof(double));
        if (avis_lu_factor(n, LU, inst->ipiv) >= 0) {
            text_add(&msg, "the model's mass matrix E is singular for these parameter values");
            status = AVIS_ERROR;
            goto done;
        }
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) R[(size_t)i * w + j] = inst->A[(size_t)i * n + j];
            for (int j = 0; j < p; j++) R[(size_t)i * w + n + j] = inst->B[(size_t)i * p + j];
            for (int j = 0; j < k; j++) R[(size_t)i * w + n + p + j] = inst->Bf[(size_t)i * k + j];
        }
        avis_lu_solve(n, LU, inst->ipiv, R, w);
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) inst->A[(size_t)i * n + j] = R[(size_t)i * w + j];
            for (int j = 0; j < p; j++) inst->B[(size_t)i * p + j] = R[(size_t)i * w + n + j];
            for (int j = 0; j < k; j++) inst->Bf[(size_t)i * k + j] = R[(size_t)i * w + n + p + j];
        }
    }
    inst->delay = FIELD(inst, F_DELAY)[0];
    inst->use_delay = md->n_delayed > 0 && inst->delay != 0.0;
    inst->use_friction = md->n_contacts > 0;
    inst->substep = INFINITY;
    if (inst->use_friction) {
        /* 0.5 / (max F_c / v_s * ||J_x B_f||_F), as Realisation.friction_substep */
        const double *Jx = FIELD(inst, F_J_X), *Fc = FIELD(inst, F_CONTACT_FORCE),
                     *vs = FIELD(inst, F_CONTACT_SCALE);
        double norm = 0.0, slope = -INFINITY;
        for (int i = 0; i < k; i++)
            for (int j = 0; j < k; j++) {
                double s = 0.0;
                for (int l = 0; l < n; l++) s += Jx[(size_t)i * n + l] * inst->Bf[(size_t)l * k + j];
                norm += s * s;
            }
        norm = sqrt(norm);
        for (int c = 0; c < md->n_contacts; c++)
            if (Fc[c] / vs[c] > slope) slope = Fc[c] / vs[c];
        if (norm != 0.0 && slope != 0.0) inst->substep = 0.5 / (slope * norm);
    }
    clear_cache(inst);
    memcpy(inst->built, par, (size_t)md->n_params * sizeof(double));
    inst->has_model = 1;
done:
    if (status != AVIS_OK && !quiet)
        avis_log(inst, status, CATEGORY_ERROR, "%s: invalid parameters: %s", fn,
                 msg.text ? msg.text : "");
    free(msg.text);
    free(delta);
    return status;
}

int parameters_changed(const avis_instance *inst) {
    return !inst->has_model
           || memcmp(inst->built, params_of(inst), (size_t)inst->md->n_params * sizeof(double)) != 0;
}

/* Outputs read before initialisation ends follow the values set so far; parameters that
 * do not build are reported by exit initialisation, not here. */
static void refresh_initialising(avis_instance *inst) {
    if (parameters_changed(inst) && build_model(inst, 1, "get") != AVIS_OK) return;
    initial_outputs(inst);
}

/* ------------------------------------------------------------------------- values */
int avis_get(avis_instance *inst, const unsigned *vr, size_t n, double *out) {
    const avis_model_data *md = inst->md;
    if ((inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALISING) && inst->outputs_stale)
        refresh_initialising(inst);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (unsigned)md->n_variables) {
            avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "no variable has value reference %u", vr[i]);
            return AVIS_ERROR;
        }
        out[i] = inst->values[vr[i]];
    }
    return AVIS_OK;
}

int avis_set(avis_instance *inst, const unsigned *vr, size_t n, const double *values) {
    const avis_model_data *md = inst->md;
    const int initialising = inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALISING;
    int problems = 0;
    for (size_t i = 0; i < n; i++) {
        const unsigned r = vr[i];
        if (r >= (unsigned)md->n_variables) { problems++; continue; }
        const int c = md->causality[r];
        if (c == AVIS_OUTPUT || c == AVIS_STRUCTURAL || (c == AVIS_PARAMETER && !initialising)
            || inst->mode == MODE_TERMINATED || !isfinite(values[i]))
            problems++;
    }
    if (problems) {
        text_buf msg = {0};
        int count = 0;
        for (size_t i = 0; i < n; i++) {
            const unsigned r = vr[i];
            const char *sep = count ? "; " : "";
            if (r >= (unsigned)md->n_variables) {
                text_add(&msg, "%sno variable has value reference %u", sep, r);
                count++;
                continue;
            }
            const char *name = md->names[r];
            const int c = md->causality[r];
            char shown[64];
            format_value(values[i], shown, sizeof shown);
            if (c == AVIS_OUTPUT) text_add(&msg, "%s%s is an output and cannot be set", sep, name);
            else if (c == AVIS_STRUCTURAL)
                text_add(&msg, "%s%s is a structural parameter (fixed at build time; rebuild "
                               "with avis build --table to change it)", sep, name);
            else if (inst->mode == MODE_TERMINATED)
                text_add(&msg, "%s%s cannot be set after terminate", sep, name);
            else if (c == AVIS_PARAMETER && !initialising)
                text_add(&msg, "%s%s is a parameter (variability fixed) and cannot change after "
                               "initialisation", sep, name);
            else if (!isfinite(values[i]))
                text_add(&msg, "%s%s = %s is not a finite number", sep, name, shown);
            else continue;
            count++;
        }
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "set rejected, nothing of the call was stored: %s",
                 msg.text ? msg.text : "");
        free(msg.text);
        return AVIS_ERROR;
    }
    for (size_t i = 0; i < n; i++) inst->values[vr[i]] = values[i];
    if (initialising && n) inst->outputs_stale = 1;
    return AVIS_OK;
}

int avis_terminate(avis_instance *inst) {
    inst->mode = MODE_TERMINATED;
    return AVIS_OK;
}

int avis_enter_initialization(avis_instance *inst) {
    inst->mode = MODE_INITIALISING;
    return AVIS_OK;
}

int avis_exit_initialization(avis_instance *inst) {
    int status = build_model(inst, 0, "exit initialisation");
    if (status != AVIS_OK) return status;
    memset(inst->x, 0, (size_t)inst->md->n * sizeof(double));
    clear_history(inst);
    inst->time = inst->start_time;
    initial_outputs(inst);
    inst->mode = MODE_STEPPING;
    return AVIS_OK;
}
