/* The FMI layer of every avis native FMU, shared by the plant, controller and floor-source
 * FMUs and by both FMI versions.
 *
 * An FMU binary is three parts:
 *   - a component core (avis_model.c: plant and controllers; avis_source.c: sampled sources)
 *     with its generated data file;
 *   - the component's description for the FMI layer, `const avis_component AVIS_COMPONENT`
 *     (avis_model_fmu.c, avis_source_fmu.c): its calls behind function pointers and the few
 *     words that differ between components;
 *   - one FMI wrapper (fmi2_cs.c or fmi3_cs.c): the standard's signatures over the
 *     version-independent instance here (avis_fmu.c: logging and its categories, the
 *     instance, variable get/set with FMI 3's `time`, FMU state).
 * A fix in the FMI layer is made once, in avis_fmu.c or the wrapper of its version.
 * Statuses are FMI's numbers (0 OK, 1 warning, 2 discard, 3 error, 4 fatal) in both versions.
 */
#ifndef AVIS_FMU_H
#define AVIS_FMU_H

#include <stddef.h>

enum { AVIS_FMU_OK = 0, AVIS_FMU_WARNING = 1, AVIS_FMU_DISCARD = 2, AVIS_FMU_ERROR = 3,
       AVIS_FMU_FATAL = 4 };
#define AVIS_FMU_MAX_CATEGORIES 8

typedef void (*avis_fmu_log_fn)(void *env, int status, const char *category,
                                const char *message);

/* The component's own instance and FMU state. An FMU binary links exactly one component,
 * whose core defines these structs (avis_model.c: the model instance and its state;
 * avis_source.c: the source, which keeps no state), so that its functions fill the
 * table below as they are, checked by the compiler. */
typedef struct avis_core avis_core;
struct avis_state;

/* What a component gives the FMI layer; `core` is the component's own instance. */
typedef struct {
    int n_categories;
    const char *const *categories;      /* the log categories; the first is for errors */
    const char *known_categories;       /* "logStatusError, ..." for an unknown one */
    const char *instantiate_failure;    /* why instantiation failed when create gave NULL */
    const char *no_set;                 /* NULL: inputs can be set; else why nothing can be */
    const char *no_input_derivatives;   /* why input derivatives are refused */
    const char *no_output_derivatives;  /* why output derivatives are refused */
    const char *no_configuration;       /* why FMI 3 configuration mode is refused */
    const char *(*token)(void);         /* FMI 2 GUID / FMI 3 instantiation token */
    unsigned (*n_variables)(void);      /* value references 0..n-1; FMI 3 `time` is n */
    avis_core *(*create)(avis_fmu_log_fn log, void *env, const char *instance_name);
    void (*destroy)(avis_core *core);
    void (*set_logging)(avis_core *core, int on);
    int (*reset)(avis_core *core);
    /* the start time (`function`: the FMI call, for a message) */
    int (*set_start_time)(avis_core *core, double t, const char *function);
    int (*enter_initialization)(avis_core *core);
    int (*exit_initialization)(avis_core *core);
    int (*do_step)(avis_core *core, double t, double h);
    int (*terminate)(avis_core *core);
    double (*time)(const avis_core *core);
    int (*get)(avis_core *core, const unsigned *vr, size_t n, double *out);
    int (*set)(avis_core *core, const unsigned *vr, size_t n, const double *values);
    /* FMU state; get_state NULL: not provided (then the others are not called) */
    struct avis_state *(*get_state)(avis_core *core, struct avis_state *reuse);
    int (*set_state)(avis_core *core, const struct avis_state *state);
    void (*free_state)(struct avis_state *state);
    size_t (*serialized_size)(const avis_core *core, const struct avis_state *state);
    int (*serialize)(avis_core *core, const struct avis_state *state, char *buf, size_t size);
    struct avis_state *(*deserialize)(avis_core *core, const char *buf, size_t size);
} avis_component;

extern const avis_component AVIS_COMPONENT;

/* One instance of the FMI layer. `emit` passes a message to the importer's logger (the
 * wrapper's; the importer's logger and environment live in the wrapper's struct, which
 * starts with this one). */
typedef struct avis_fmu avis_fmu;
struct avis_fmu {
    avis_core *core;
    void (*emit)(const avis_fmu *fmu, int status, const char *category, const char *message);
    int enabled[AVIS_FMU_MAX_CATEGORIES];
};

/* Create the component's core for `fmu` (emit set; every category on or off with
 * logging_on): AVIS_FMU_ERROR with a message through `emit` when it cannot be made. */
int avis_fmu_start(avis_fmu *fmu, const char *function, const char *instance_name,
                   int logging_on);
void avis_fmu_stop(avis_fmu *fmu);
/* An error message "function: why" (always passed on); returns AVIS_FMU_ERROR. */
int avis_fmu_refuse(const avis_fmu *fmu, const char *function, const char *why);
int avis_fmu_set_debug_logging(avis_fmu *fmu, const char *function, int logging_on,
                               size_t n_categories, const char *const categories[]);
int avis_fmu_set_start_time(avis_fmu *fmu, double t, const char *function);
/* Values by value reference (n_values: what the importer says it passed, FMI 3);
 * with_time: value reference n_variables is the independent variable (FMI 3). */
int avis_fmu_get(avis_fmu *fmu, const char *function, const unsigned vr[], size_t n,
                 double values[], size_t n_values, int with_time);
int avis_fmu_set(avis_fmu *fmu, const char *function, const unsigned vr[], size_t n,
                 const double values[], size_t n_values, int with_time);
/* A call for a type the FMU has none of: OK when empty, else an error naming `kind`. */
int avis_fmu_no_variables(const avis_fmu *fmu, const char *function, size_t n,
                          const char *kind);
/* FMU state: `unsupported` is why, when the component keeps none. */
int avis_fmu_get_state(avis_fmu *fmu, const char *function, const char *unsupported,
                       void **state);
int avis_fmu_set_state(avis_fmu *fmu, const char *function, const char *unsupported,
                       const void *state);
int avis_fmu_free_state(avis_fmu *fmu, const char *function, const char *unsupported,
                        void **state);
int avis_fmu_serialized_size(avis_fmu *fmu, const char *function, const char *unsupported,
                             const void *state, size_t *size);
int avis_fmu_serialize(avis_fmu *fmu, const char *function, const char *unsupported,
                       const void *state, char *buf, size_t size);
int avis_fmu_deserialize(avis_fmu *fmu, const char *function, const char *unsupported,
                         const char *buf, size_t size, void **state);

#endif
