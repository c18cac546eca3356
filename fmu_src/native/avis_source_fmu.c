/* The sampled-source core (avis_source.c: the floor-motion source FMU) as the FMI layer's
 * component (avis_fmu.h): Real outputs only, no inputs, no parameters, no FMU state. */
#include "avis_fmu.h"
#include "avis_source.h"

extern const avis_source_data AVIS_SOURCE;

static const char *const CATEGORIES[] = {"logStatusError"};

static const char *token(void) { return AVIS_SOURCE.token; }
static unsigned n_variables(void) { return (unsigned)AVIS_SOURCE.n_outputs; }

static void *create(avis_fmu_log_fn log, void *env, const char *instance_name) {
    (void)instance_name;  /* the samples are compiled in: nothing is named or read */
    return avis_source_new(&AVIS_SOURCE, log, env);
}
static void destroy(void *core) { avis_source_free(core); }
static void set_logging(void *core, int on) { avis_source_set_logging(core, on); }
static int reset(void *core) { return avis_source_reset(core); }
static int set_start_time(void *core, double t, const char *function) {
    (void)function;  /* the core names the time itself */
    return avis_source_set_start_time(core, t);
}
static int enter_initialization(void *core) { return avis_source_enter_initialization(core); }
static int exit_initialization(void *core) { return avis_source_exit_initialization(core); }
static int do_step(void *core, double t, double h) { return avis_source_do_step(core, t, h); }
static int terminate(void *core) { return avis_source_terminate(core); }
static double time_of(const void *core) { return avis_source_time(core); }
static int get(void *core, const unsigned *vr, size_t n, double *out) {
    return avis_source_get(core, vr, n, out);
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
    .create = create, .destroy = destroy, .set_logging = set_logging, .reset = reset,
    .set_start_time = set_start_time, .enter_initialization = enter_initialization,
    .exit_initialization = exit_initialization, .do_step = do_step, .terminate = terminate,
    .time = time_of, .get = get, .set = NULL, .get_state = NULL,
};
