/* The model core of every avis native FMU: one generic runtime, one generated data file.
 *
 * The generator (avis.build_scripts.native) writes the model's descriptor form
 *
 *     E x' = A_xx x + A_xa a + B_x u + F_x f,   0 = A_ax x + A_aa a + B_a u + F_a f,
 *     y = C_x x + C_a a + D u + F_y f,          v = J_x x + J_u u (contact velocities)
 *
 * as one flat vector of numbers X (the fields in the order of avis.physics.descriptor.
 * NUMERIC_FIELDS), affine in the settable parameters: X(p) = X0 + sum_j (p_j - p0_j) X_j,
 * with the sensitivities X_j stored sparsely. This file rebuilds X for the parameter values
 * set, checks them, eliminates the algebraic variables and divides by E (the rule of
 * Descriptor.to_state_space), and steps the result exactly as avis.physics.PlantStepper
 * does (held inputs and ramps, one matrix exponential per step size, cached; the delay
 * line; friction forces held over sub-steps).
 *
 * Value references: inputs 0..p-1 (descriptor input order), outputs p..p+q-1, parameters
 * p+q..p+q+n_params-1.
 */
#ifndef AVIS_MODEL_H
#define AVIS_MODEL_H

#include <stddef.h>

enum { AVIS_INPUT = 0, AVIS_OUTPUT = 1, AVIS_PARAMETER = 2, AVIS_STRUCTURAL = 3 };
enum { AVIS_RULE_FINITE = 0, AVIS_RULE_POSITIVE = 1, AVIS_RULE_NON_NEGATIVE = 2 };
enum { AVIS_OK = 0, AVIS_WARNING = 1, AVIS_DISCARD = 2, AVIS_ERROR = 3, AVIS_FATAL = 4 };

/* The numeric fields of the descriptor, in order (avis.physics.descriptor.NUMERIC_FIELDS). */
enum {
    F_E, F_A_XX, F_A_XA, F_A_AX, F_A_AA, F_B_X, F_B_A, F_F_X, F_F_A, F_C_X, F_C_A, F_D, F_F_Y,
    F_J_X, F_J_U, F_CONTACT_FORCE, F_CONTACT_SCALE, F_DELAY, AVIS_N_FIELDS
};

/* A sparse set of sensitivities: entries sens_start[j] .. sens_start[j+1]-1 belong to
 * parameter j (index sens_index into the flat vector, value sens_value per unit of p_j). */
typedef struct {
    const int *start;
    const int *index;
    const double *value;
} avis_sensitivity;

/* A symmetric matrix (affine in the parameters like X) that must be positive definite:
 * lambda_min > 1e-9 max(lambda_max, 1), e.g. the suspension's stiffness matrix. */
typedef struct {
    int n;
    const double *nominal;
    avis_sensitivity sensitivity;
    const char *message;
} avis_check;

typedef struct {
    const char *model_identifier;
    const char *token;                 /* FMI 2 GUID / FMI 3 instantiation token */
    int n, m, p, q, k;                 /* states, algebraic, inputs, outputs, force rows */
    int n_contacts;
    const int *contact_dims;
    int n_delayed;
    const int *delayed;                /* input indices reaching the model `delay` late */
    int n_ramps;
    const int *ramp_position;          /* input moving as u_p + (t - t_k) u_r ... */
    const int *ramp_rate;              /* ... with this rate input held */
    int n_numeric;
    const int *field_offset;           /* AVIS_N_FIELDS + 1 offsets into the flat vector */
    const double *numeric;             /* X0 */
    int n_variables;
    const char *const *names;          /* by value reference */
    const double *start;               /* by value reference (outputs: 0) */
    const signed char *causality;      /* by value reference */
    int n_params;
    const signed char *rule;           /* per parameter */
    const double *lower, *upper;       /* accepted range per parameter (+-inf: none) */
    const double *off_value;           /* also accepted (an effect's off value); NaN: none */
    const char *const *value_problem;  /* non-NULL: why off_value is refused here */
    avis_sensitivity sensitivity;      /* per parameter; structural ones have none */
    const char *const *algebraic_names;
    int n_checks;
    const avis_check *checks;
} avis_model_data;

typedef void (*avis_log_fn)(void *env, int status, const char *category, const char *message);

/* The instance is the FMI layer's component core (struct avis_core of avis_fmu.h). */
typedef struct avis_core avis_instance;

avis_instance *avis_new(const avis_model_data *md, avis_log_fn log, void *env,
                        const char *instance_name);
void avis_free(avis_instance *inst);
void avis_reset(avis_instance *inst);
void avis_set_logging(avis_instance *inst, int on);

/* Values by value reference; set checks finiteness and what may be set now
 * (initialising: inputs and parameters; running: inputs). */
int avis_get(avis_instance *inst, const unsigned *vr, size_t n, double *out);
int avis_set(avis_instance *inst, const unsigned *vr, size_t n, const double *values);
int avis_enter_initialization(avis_instance *inst);
int avis_exit_initialization(avis_instance *inst);
int avis_do_step(avis_instance *inst, double t, double h);
int avis_terminate(avis_instance *inst);
double avis_time(const avis_instance *inst);
void avis_set_start_time(avis_instance *inst, double t);
const char *avis_instance_name(const avis_instance *inst);

/* FMU state: everything needed to continue later (x, time, values, delay line, mode). */
typedef struct avis_state avis_state;
avis_state *avis_get_state(avis_instance *inst, avis_state *reuse);
int avis_set_state(avis_instance *inst, const avis_state *state);
void avis_free_state(avis_state *state);
size_t avis_serialized_size(const avis_instance *inst, const avis_state *state);
int avis_serialize(avis_instance *inst, const avis_state *state, char *buf, size_t size);
avis_state *avis_deserialize(avis_instance *inst, const char *buf, size_t size);

/* Logging (errors are always passed on; the rest only with logging on). */
void avis_log(avis_instance *inst, int status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

#endif
