/* The sampled-source core (avis_source.c: the floor-motion source FMU) as the FMI layer's
 * component (avis_fmu.h): Real outputs only, no inputs, no parameters, no FMU state. */
#include "avis_fmu.h"
#include "avis_source.h"

extern const avis_source_data AVIS_SOURCE;

static const char *const CATEGORIES[] = {"logStatusError"};

static const char *token(void) { return AVIS_SOURCE.token; }
static unsigned n_variables(void) { return (unsigned)AVIS_SOURCE.n_outputs; }

static avis_core *create(avis_fmu_log_fn log, void *env, const char *instance_name) {
    (void)instance_name;  /* the samples are compiled in: nothing is named or read */
    return avis_source_new(&AVIS_SOURCE, log, env);
}
static int set_start_time(avis_core *core, double t, const char *function) {
    (void)function;  /* the core names the time itself */
    return avis_source_set_start_time(core, t);
}

const avis_component AVIS_COMPONENT = {
    .n_categories = 1,
    .categories = CATEGORIES,
    .known_categories = "logStatusError",
    .instantiate_failure = "out of memory",
    .no_set = "this FMU has outputs only: nothing can be set",
    .no_input_derivatives = "this FMU has no inputs",
    .no_output_derivatives = "output derivatives are not provided (maxOutputDerivativeOrder "
                             "is 0; the rates are outputs of their own)",
    .no_configuration = "this FMU has no structural parameters",
    .token = token, .n_variables = n_variables,
    .create = create, .destroy = avis_source_free, .set_logging = avis_source_set_logging,
    .reset = avis_source_reset, .set_start_time = set_start_time,
    .enter_initialization = avis_source_enter_initialization,
    .exit_initialization = avis_source_exit_initialization, .do_step = avis_source_do_step,
    .terminate = avis_source_terminate, .time = avis_source_time, .get = avis_source_get,
    .set = NULL, .get_state = NULL,
};
