/* The model core (avis_model.c: plant and controller FMUs) as the FMI layer's component
 * (avis_fmu.h): its functions as they are, and the few that bind the model data or differ. */
#include <math.h>

#include "avis_fmu.h"
#include "avis_model.h"

extern const avis_model_data AVIS_MODEL;

static const char *const CATEGORIES[] = {"logStatusError", "logStatusWarning", "logAll"};

static const char *token(void) { return AVIS_MODEL.token; }
static unsigned n_variables(void) { return (unsigned)AVIS_MODEL.n_variables; }

static avis_core *create(avis_fmu_log_fn log, void *env, const char *instance_name) {
    return avis_new(&AVIS_MODEL, log, env, instance_name);
}
static int reset(avis_core *core) {
    avis_reset(core);
    return AVIS_OK;
}

static int set_start_time(avis_core *core, double t, const char *function) {
    if (!isfinite(t)) {
        avis_log(core, AVIS_ERROR, "logStatusError", "%s: startTime is not finite", function);
        return AVIS_ERROR;
    }
    avis_set_start_time(core, t);
    return AVIS_OK;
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
    .create = create, .destroy = avis_free, .set_logging = avis_set_logging, .reset = reset,
    .set_start_time = set_start_time, .enter_initialization = avis_enter_initialization,
    .exit_initialization = avis_exit_initialization, .do_step = avis_do_step,
    .terminate = avis_terminate, .time = avis_time, .get = avis_get, .set = avis_set,
    /* FMU state: x, time, every value, the delay line and the mode. */
    .get_state = avis_get_state, .set_state = avis_set_state, .free_state = avis_free_state,
    .serialized_size = avis_serialized_size, .serialize = avis_serialize,
    .deserialize = avis_deserialize,
};
