/* The core of avis's sampled-source FMUs (e.g. the floor-motion source): outputs read from
 * samples on a uniform time grid, no inputs, no states beyond the time.
 *
 * The generator (avis.build_scripts.native.source) writes one data file that defines
 * `const avis_source_data AVIS_SOURCE`: the grid (sample k at t_0 + k h, k = 0..n-1), the
 * samples of the outputs that move (the others are zero), and for each output the output
 * that is its rate (-1: none).
 *
 * Output values at time t (avis_source_eval):
 *   - on the grid (|t - t_k| <= grid_tolerance * h): exactly the samples of row k;
 *   - between t_k and t_k+1, with off_grid == AVIS_SOURCE_RAMP: the ramp held from row k,
 *     value_k + (t - t_k) rate_k for an output with a rate, the sample of row k otherwise
 *     (a rate is held): what a plant that holds its inputs as ramps over a step sees;
 *     with AVIS_SOURCE_REFUSE: an error naming t and the nearest grid points;
 *   - before t_0 or after t_{n-1}: an error naming t and the record's span.
 * Before fmi2ExitInitializationMode (instantiated, initialisation mode) the outputs are
 * zero with initialization == AVIS_SOURCE_INIT_ZERO (an importer that passes values on
 * during initialisation, as libcosim does, then starts the loop as the avis master does:
 * the floor reaches its consumers at the first step), the values at the start time with
 * AVIS_SOURCE_INIT_SAMPLE.
 * Value references: the outputs 0..n_outputs-1.
 */
#ifndef AVIS_SOURCE_H
#define AVIS_SOURCE_H

#include <stddef.h>

enum { AVIS_SOURCE_RAMP = 0, AVIS_SOURCE_REFUSE = 1 };
enum { AVIS_SOURCE_INIT_ZERO = 0, AVIS_SOURCE_INIT_SAMPLE = 1 };
enum { AVIS_SOURCE_OK = 0, AVIS_SOURCE_WARNING = 1, AVIS_SOURCE_DISCARD = 2,
       AVIS_SOURCE_ERROR = 3, AVIS_SOURCE_FATAL = 4 };

typedef struct {
    const char *model_identifier;
    const char *token;             /* FMI 2 GUID / FMI 3 instantiation token */
    double start_time;             /* t_0, s */
    double step;                   /* h, s */
    int n_samples;                 /* n >= 2 */
    int n_outputs;
    const char *const *names;      /* by value reference */
    const int *column;             /* by value reference: column of `samples`, -1: zero */
    const int *rate_of;            /* by value reference: the output that is its rate, -1 */
    int n_columns;
    const double *samples;         /* n_samples rows of n_columns, row-major */
    int off_grid;                  /* AVIS_SOURCE_RAMP or AVIS_SOURCE_REFUSE */
    double grid_tolerance;         /* a time within this fraction of h of t_k is t_k */
    int initialization;            /* AVIS_SOURCE_INIT_ZERO or AVIS_SOURCE_INIT_SAMPLE */
} avis_source_data;

typedef void (*avis_source_log_fn)(void *env, int status, const char *category,
                                   const char *message);

/* The source is the FMI layer's component core (struct avis_core of avis_fmu.h). */
typedef struct avis_core avis_source;

avis_source *avis_source_new(const avis_source_data *data, avis_source_log_fn log, void *env);
void avis_source_free(avis_source *src);
void avis_source_set_logging(avis_source *src, int on);
int avis_source_reset(avis_source *src);
int avis_source_set_start_time(avis_source *src, double t);
int avis_source_enter_initialization(avis_source *src);
int avis_source_exit_initialization(avis_source *src);
int avis_source_do_step(avis_source *src, double t, double h);
int avis_source_terminate(avis_source *src);
int avis_source_get(avis_source *src, const unsigned *vr, size_t n, double *out);
/* The outputs at time t into out[n_outputs] (AVIS_SOURCE_ERROR, with a message in
 * `why`, when t is outside the record or off the grid where that is refused). */
int avis_source_eval(const avis_source_data *data, double t, double *out, char *why,
                     size_t why_size);
double avis_source_time(const avis_source *src);
void avis_source_log(avis_source *src, int status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

#endif
