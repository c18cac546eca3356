/* FMU state of the avis native runtime: get, set, free, serialize (x, time, every value,
 * the parameters the model was built from, the delay line, the mode). */
#include "avis_internal.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------------- FMU state */
void avis_free_state(avis_state *s) {
    if (!s) return;
    free(s->x); free(s->values); free(s->built); free(s->hist_t); free(s->hist_v);
    free(s);
}

avis_state *avis_get_state(avis_instance *inst, avis_state *reuse) {
    const avis_model_data *md = inst->md;
    avis_state *s = reuse;
    if (s) {
        free(s->hist_t); free(s->hist_v);
        s->hist_t = s->hist_v = NULL;
    } else {
        s = zalloc(1, sizeof *s);
        if (!s) return NULL;
        s->x = zalloc((size_t)md->n, sizeof(double));
        s->values = zalloc((size_t)md->n_variables, sizeof(double));
        s->built = zalloc((size_t)md->n_params, sizeof(double));
        if (!s->x || !s->values || !s->built) { avis_free_state(s); return NULL; }
    }
    s->hist_t = zalloc((size_t)inst->hist_len, sizeof(double));
    s->hist_v = zalloc((size_t)inst->hist_len * md->n_delayed, sizeof(double));
    if (!s->hist_t || !s->hist_v) { avis_free_state(s); return NULL; }
    s->mode = inst->mode;
    s->has_model = inst->has_model;
    s->time = inst->time;
    memcpy(s->x, inst->x, (size_t)md->n * sizeof(double));
    memcpy(s->values, inst->values, (size_t)md->n_variables * sizeof(double));
    memcpy(s->built, inst->built, (size_t)md->n_params * sizeof(double));
    s->hist_len = inst->hist_len;
    for (int i = 0; i < inst->hist_len; i++) {
        const int slot = SLOT(inst, i);
        s->hist_t[i] = inst->hist_t[slot];
        memcpy(s->hist_v + (size_t)i * md->n_delayed, inst->hist_v + (size_t)slot * md->n_delayed,
               (size_t)md->n_delayed * sizeof(double));
    }
    return s;
}

int avis_set_state(avis_instance *inst, const avis_state *s) {
    const avis_model_data *md = inst->md;
    while (inst->hist_cap < s->hist_len)
        if (!grow_history(inst)) return AVIS_FATAL;
    memcpy(inst->values, s->values, (size_t)md->n_variables * sizeof(double));
    memcpy(inst->x, s->x, (size_t)md->n * sizeof(double));
    inst->time = s->time;
    inst->mode = s->mode;
    inst->hist_head = 0;
    inst->hist_len = s->hist_len;
    if (s->hist_len) {
        memcpy(inst->hist_t, s->hist_t, (size_t)s->hist_len * sizeof(double));
        memcpy(inst->hist_v, s->hist_v, (size_t)s->hist_len * md->n_delayed * sizeof(double));
    }
    if (parameters_changed(inst) && build_model(inst, inst->mode != MODE_STEPPING, "set state")
        != AVIS_OK && inst->mode == MODE_STEPPING)
        return AVIS_ERROR;
    inst->outputs_stale = 0;
    return AVIS_OK;
}

/* Serialized layout: magic, the token's hash, sizes, then the doubles of the state. */
static const char MAGIC[8] = {'A', 'V', 'I', 'S', 'S', 'T', '0', '1'};

static uint64_t token_hash(const char *token) {
    uint64_t h = 1469598103934665603ULL;  /* FNV-1a */
    for (const unsigned char *c = (const unsigned char *)token; *c; c++) {
        h ^= *c;
        h *= 1099511628211ULL;
    }
    return h;
}

static size_t serialized_size(const avis_model_data *md, int hist_len) {
    return sizeof MAGIC + sizeof(uint64_t) + 5 * sizeof(int32_t)
           + sizeof(double) * (1 + (size_t)md->n + md->n_variables + md->n_params
                               + (size_t)hist_len * (1 + md->n_delayed));
}

size_t avis_serialized_size(const avis_instance *inst, const avis_state *s) {
    return serialized_size(inst->md, s->hist_len);
}

int avis_serialize(avis_instance *inst, const avis_state *s, char *buf, size_t size) {
    const avis_model_data *md = inst->md;
    const size_t need = serialized_size(md, s->hist_len);
    if (!buf || size < need) {
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "serialize: buffer of %zu bytes, %zu needed",
                 size, need);
        return AVIS_ERROR;
    }
    char *at = buf;
    const uint64_t hash = token_hash(md->token);
    const int32_t ints[5] = {md->n, md->n_variables, md->n_delayed, s->hist_len,
                             s->mode * 2 + s->has_model};
    memcpy(at, MAGIC, sizeof MAGIC); at += sizeof MAGIC;
    memcpy(at, &hash, sizeof hash); at += sizeof hash;
    memcpy(at, ints, sizeof ints); at += sizeof ints;
    memcpy(at, &s->time, sizeof(double)); at += sizeof(double);
    memcpy(at, s->x, (size_t)md->n * sizeof(double)); at += (size_t)md->n * sizeof(double);
    memcpy(at, s->values, (size_t)md->n_variables * sizeof(double));
    at += (size_t)md->n_variables * sizeof(double);
    memcpy(at, s->built, (size_t)md->n_params * sizeof(double));
    at += (size_t)md->n_params * sizeof(double);
    memcpy(at, s->hist_t, (size_t)s->hist_len * sizeof(double));
    at += (size_t)s->hist_len * sizeof(double);
    memcpy(at, s->hist_v, (size_t)s->hist_len * md->n_delayed * sizeof(double));
    return AVIS_OK;
}

avis_state *avis_deserialize(avis_instance *inst, const char *buf, size_t size) {
    const avis_model_data *md = inst->md;
    const size_t head = sizeof MAGIC + sizeof(uint64_t) + 5 * sizeof(int32_t);
    uint64_t hash;
    int32_t ints[5];
    if (!buf || size < head || memcmp(buf, MAGIC, sizeof MAGIC) != 0) {
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "deserialize: not a serialized state of an "
                 "avis native FMU");
        return NULL;
    }
    memcpy(&hash, buf + sizeof MAGIC, sizeof hash);
    memcpy(ints, buf + sizeof MAGIC + sizeof hash, sizeof ints);
    if (hash != token_hash(md->token) || ints[0] != md->n || ints[1] != md->n_variables
        || ints[2] != md->n_delayed || ints[3] < 0 || size < serialized_size(md, ints[3])) {
        avis_log(inst, AVIS_ERROR, CATEGORY_ERROR, "deserialize: the state was saved by another "
                 "model (token or sizes differ) or is truncated");
        return NULL;
    }
    avis_state *s = zalloc(1, sizeof *s);
    if (!s) return NULL;
    s->hist_len = ints[3];
    s->mode = ints[4] / 2;
    s->has_model = ints[4] % 2;
    s->x = zalloc((size_t)md->n, sizeof(double));
    s->values = zalloc((size_t)md->n_variables, sizeof(double));
    s->built = zalloc((size_t)md->n_params, sizeof(double));
    s->hist_t = zalloc((size_t)s->hist_len, sizeof(double));
    s->hist_v = zalloc((size_t)s->hist_len * md->n_delayed, sizeof(double));
    if (!s->x || !s->values || !s->built || !s->hist_t || !s->hist_v) {
        avis_free_state(s);
        return NULL;
    }
    const char *at = buf + head;
    memcpy(&s->time, at, sizeof(double)); at += sizeof(double);
    memcpy(s->x, at, (size_t)md->n * sizeof(double)); at += (size_t)md->n * sizeof(double);
    memcpy(s->values, at, (size_t)md->n_variables * sizeof(double));
    at += (size_t)md->n_variables * sizeof(double);
    memcpy(s->built, at, (size_t)md->n_params * sizeof(double));
    at += (size_t)md->n_params * sizeof(double);
    memcpy(s->hist_t, at, (size_t)s->hist_len * sizeof(double));
    at += (size_t)s->hist_len * sizeof(double);
    memcpy(s->hist_v, at, (size_t)s->hist_len * md->n_delayed * sizeof(double));
    return s;
}
