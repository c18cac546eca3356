/* The version-independent FMI layer (avis_fmu.h): logging and its categories, the
 * instance, variable get/set, FMU state. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avis_fmu.h"

#define COMPONENT AVIS_COMPONENT

/* Errors always pass; the rest only in a category the importer switched on. */
static void log_adapter(void *env, int status, const char *category, const char *message) {
    const avis_fmu *fmu = env;
    if (status < AVIS_FMU_ERROR) {
        int on = 0;
        for (int i = 0; i < COMPONENT.n_categories; i++)
            if (fmu->enabled[i] && strcmp(category, COMPONENT.categories[i]) == 0) on = 1;
        if (!on) return;
    }
    fmu->emit(fmu, status, category, message);
}

static int say(const avis_fmu *fmu, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

static int say(const avis_fmu *fmu, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    const int len = vsnprintf(NULL, 0, fmt, args);
    va_end(args);
    if (len < 0) return AVIS_FMU_ERROR;
    char *text = malloc((size_t)len + 1);
    if (!text) return AVIS_FMU_ERROR;
    va_start(args, fmt);
    vsnprintf(text, (size_t)len + 1, fmt, args);
    va_end(args);
    fmu->emit(fmu, AVIS_FMU_ERROR, COMPONENT.categories[0], text);
    free(text);
    return AVIS_FMU_ERROR;
}

int avis_fmu_refuse(const avis_fmu *fmu, const char *function, const char *why) {
    return say(fmu, "%s: %s", function, why);
}

int avis_fmu_start(avis_fmu *fmu, const char *function, const char *instance_name,
                   int logging_on) {
    for (int i = 0; i < COMPONENT.n_categories; i++) fmu->enabled[i] = logging_on;
    fmu->core = COMPONENT.create(log_adapter, fmu, instance_name);
    if (!fmu->core) return avis_fmu_refuse(fmu, function, COMPONENT.instantiate_failure);
    COMPONENT.set_logging(fmu->core, logging_on);
    return AVIS_FMU_OK;
}

void avis_fmu_stop(avis_fmu *fmu) { COMPONENT.destroy(fmu->core); }

int avis_fmu_set_debug_logging(avis_fmu *fmu, const char *function, int logging_on,
                               size_t n_categories, const char *const categories[]) {
    const int n = COMPONENT.n_categories;
    if (n_categories == 0)
        for (int i = 0; i < n; i++) fmu->enabled[i] = logging_on;
    for (size_t k = 0; k < n_categories; k++) {
        int found = 0;
        for (int i = 0; i < n; i++)
            if (categories[k] && strcmp(categories[k], COMPONENT.categories[i]) == 0) {
                fmu->enabled[i] = logging_on;
                found = 1;
            }
        if (!found)
            return say(fmu, "%s: unknown log category %s (known: %s)", function,
                       categories[k] ? categories[k] : "(null)", COMPONENT.known_categories);
    }
    int any = 0;
    for (int i = 0; i < n; i++) any |= fmu->enabled[i];
    COMPONENT.set_logging(fmu->core, logging_on && any);
    return AVIS_FMU_OK;
}

int avis_fmu_set_start_time(avis_fmu *fmu, double t, const char *function) {
    return COMPONENT.set_start_time(fmu->core, t, function);
}

/* ------------------------------------------------------------------------- values */
int avis_fmu_get(avis_fmu *fmu, const char *function, const unsigned vr[], size_t n,
                 double values[], size_t n_values, int with_time) {
    if (n == 0) return AVIS_FMU_OK;
    if (!vr || !values) return AVIS_FMU_ERROR;
    if (n_values != n)
        return avis_fmu_refuse(fmu, function, "nValues must equal nValueReferences "
                               "(every variable is a scalar)");
    const unsigned time_vr = COMPONENT.n_variables();
    for (size_t i = 0; with_time && i < n; i++) {
        if (vr[i] == time_vr) {  /* rare: one variable at a time */
            for (size_t j = 0; j < n; j++) {
                if (vr[j] == time_vr) values[j] = COMPONENT.time(fmu->core);
                else if (COMPONENT.get(fmu->core, &vr[j], 1, &values[j]) != AVIS_FMU_OK)
                    return AVIS_FMU_ERROR;
            }
            return AVIS_FMU_OK;
        }
    }
    return COMPONENT.get(fmu->core, vr, n, values);
}

int avis_fmu_set(avis_fmu *fmu, const char *function, const unsigned vr[], size_t n,
                 const double values[], size_t n_values, int with_time) {
    if (n == 0) return AVIS_FMU_OK;
    if (!COMPONENT.set) return avis_fmu_refuse(fmu, function, COMPONENT.no_set);
    if (!vr || !values) return AVIS_FMU_ERROR;
    if (n_values != n)
        return avis_fmu_refuse(fmu, function, "nValues must equal nValueReferences "
                               "(every variable is a scalar)");
    const unsigned time_vr = COMPONENT.n_variables();
    for (size_t i = 0; with_time && i < n; i++)
        if (vr[i] == time_vr)
            return avis_fmu_refuse(fmu, function, "time is the independent variable and "
                                   "cannot be set");
    return COMPONENT.set(fmu->core, vr, n, values);
}

int avis_fmu_no_variables(const avis_fmu *fmu, const char *function, size_t n,
                          const char *kind) {
    if (n == 0) return AVIS_FMU_OK;
    return say(fmu, "%s: this FMU has no %s variables", function, kind);
}

/* ------------------------------------------------------------------------- FMU state */
#define NEEDS_STATE() \
    do { if (!COMPONENT.get_state) return avis_fmu_refuse(fmu, function, unsupported); } while (0)

int avis_fmu_get_state(avis_fmu *fmu, const char *function, const char *unsupported,
                       void **state) {
    NEEDS_STATE();
    if (!state) return AVIS_FMU_ERROR;
    void *s = COMPONENT.get_state(fmu->core, *state);
    if (!s) return avis_fmu_refuse(fmu, function, "out of memory");
    *state = s;
    return AVIS_FMU_OK;
}

int avis_fmu_set_state(avis_fmu *fmu, const char *function, const char *unsupported,
                       const void *state) {
    NEEDS_STATE();
    if (!state) return avis_fmu_refuse(fmu, function, "no state given");
    return COMPONENT.set_state(fmu->core, state);
}

int avis_fmu_free_state(avis_fmu *fmu, const char *function, const char *unsupported,
                        void **state) {
    NEEDS_STATE();
    if (state) {
        COMPONENT.free_state(*state);
        *state = NULL;
    }
    return AVIS_FMU_OK;
}

int avis_fmu_serialized_size(avis_fmu *fmu, const char *function, const char *unsupported,
                             const void *state, size_t *size) {
    NEEDS_STATE();
    if (!size) return AVIS_FMU_ERROR;
    if (!state) return avis_fmu_refuse(fmu, function, "no state given");
    *size = COMPONENT.serialized_size(fmu->core, state);
    return AVIS_FMU_OK;
}

int avis_fmu_serialize(avis_fmu *fmu, const char *function, const char *unsupported,
                       const void *state, char *buf, size_t size) {
    NEEDS_STATE();
    if (!state) return avis_fmu_refuse(fmu, function, "no state given");
    return COMPONENT.serialize(fmu->core, state, buf, size);
}

int avis_fmu_deserialize(avis_fmu *fmu, const char *function, const char *unsupported,
                         const char *buf, size_t size, void **state) {
    NEEDS_STATE();
    if (!state) return AVIS_FMU_ERROR;
    void *s = COMPONENT.deserialize(fmu->core, buf, size);
    if (!s) return AVIS_FMU_ERROR;
    COMPONENT.free_state(*state);
    *state = s;
    return AVIS_FMU_OK;
}
