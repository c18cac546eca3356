/* The model core (avis_model.c: plant and controller FMUs) as the FMI layer's component
 * (avis_fmu.h). */
#include <math.h>

#include "avis_fmu.h"
#include "avis_model.h"

extern const avis_model_data AVIS_MODEL;

static const char *const CATEGORIES[] = {"logStatusError", "logStatusWarning", "logAll"};

static const char *token(void) { return AVIS_MODEL.token; }
static unsigned n_variables(void) { return (unsigned)AVIS_MODEL.n_variables; }

static void *create(avis_fmu_log_fn log, void *env, const char *instance_name) {
    return avis_new(&AVIS_MODEL, log, env, instance_name);
}
static void destroy(void *core) { avis_free(core); }
static void set_logging(void *core, int on) { avis_set_logging(core, on); }
static int reset(void *core) {
    avis_reset(core);
    return AVIS_OK;
}

static int set_start_time(void *core, double t, const char *function) {
    if (!isfinite(t)) {
        avis_log(core, AVIS_ERROR, "logStatusError", "%s: startTime is not finite", function);
        return AVIS_ERROR;
    }
    avis_set_start_time(core, t);
    return AVIS_OK;
}

static int enter_initialization(void *core) { return avis_enter_initialization(core); }
static int exit_initialization(void *core) { return avis_exit_initialization(core); }
static int do_step(void *core, double t, double h) { return avis_do_step(core, t, h); }
static int terminate(void *core) { return avis_terminate(core); }
static double time_of(const void *core) { return avis_time(core); }
static int get(void *core, const unsigned *vr, size_t n, double *out) {
    return avis_get(core, vr, n, out);
}
static int set(void *core, const unsigned *vr, size_t n, const double *values) {
    return avis_set(core, vr, n, values);
}

/* FMU state: x, time, every value, the delay line and the mode. */
static void *get_state(void *core, void *reuse) { return avis_get_state(core, reuse); }
static int set_state(void *core, const void *state) { return avis_set_state(core, state); }
static void free_state(void *state) { avis_free_state(state); }
static size_t serialized_size(const void *core, const void *state) {
    return avis_serialized_size(core, state);
}
static int serialize(void *core, const void *state, char *buf, size_t size) {
    return avis_serialize(core, state, buf, size);
}
static void *deserialize(void *core, const char *buf, size_t size) {
    return avis_deserialize(core, buf, size);
}

const avis_component AVIS_COMPONENT = {
    .n_categories = 3,
    .categories = CATEGORIES,
    .known_categories = "logStatusError, logStatusWarning, logAll",
    .instantiate_failure = "out of memory, or the start values do not make a model (see the "
                           "message before)",
    .no_set = NULL,
    .no_input_derivatives = "input derivatives are not used (canInterpolateInputs is false: "
                            "the inputs are held over a step)",
    .no_output_derivatives = "output derivatives are not provided (maxOutputDerivativeOrder "
                             "is 0)",
    .no_configuration = "this FMU has no structural parameters in the FMI 3 sense (rebuild "
                        "with avis build --table)",
    .token = token, .n_variables = n_variables,
    .create = create, .destroy = destroy, .set_logging = set_logging, .reset = reset,
    .set_start_time = set_start_time, .enter_initialization = enter_initialization,
    .exit_initialization = exit_initialization, .do_step = do_step, .terminate = terminate,
    .time = time_of, .get = get, .set = set,
    .get_state = get_state, .set_state = set_state, .free_state = free_state,
    .serialized_size = serialized_size, .serialize = serialize, .deserialize = deserialize,
};
