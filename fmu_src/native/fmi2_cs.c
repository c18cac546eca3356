/* FMI 2.0 co-simulation interface of every avis native FMU: the standard's signatures over
 * the FMI layer (avis_fmu.c) and the FMU's component (AVIS_COMPONENT: the model core of
 * plant and controller FMUs, or the sampled source).
 *
 * Only Real variables exist; every other type answers fmi2Error unless the call is empty.
 * Errors are always passed to the logger (category logStatusError); the other categories
 * (the component's) only with logging on.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "avis_fmu.h"

typedef struct {
    avis_fmu base;  /* first: an avis_fmu * is an fmu2 * */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char *name;
} fmu2;

/* The logger takes a printf format: pass the message with every '%' doubled. */
static void pass_message(fmi2CallbackLogger logger, fmi2ComponentEnvironment env,
                         const char *name, int status, const char *category, const char *text) {
    size_t extra = 0;
    for (const char *c = text; *c; c++) extra += *c == '%';
    char *escaped = malloc(strlen(text) + extra + 1);
    if (!escaped) return;
    char *out = escaped;
    for (const char *c = text; *c; c++) {
        *out++ = *c;
        if (*c == '%') *out++ = '%';
    }
    *out = '\0';
    logger(env, name, (fmi2Status)status, category, escaped);
    free(escaped);
}

static void emit(const avis_fmu *base, int status, const char *category, const char *message) {
    const fmu2 *fmu = (const fmu2 *)base;
    if (fmu->logger) pass_message(fmu->logger, fmu->env, fmu->name, status, category, message);
}

#define FMU ((fmu2 *)c)
#define BASE (&FMU->base)
#define REQUIRE(c) do { if (!(c)) return fmi2Error; } while (0)
#define CALL(expr) return (fmi2Status)(expr)
#define REFUSE(function, why) REQUIRE(c); CALL(avis_fmu_refuse(BASE, function, why))
/* A function this FMU does not provide: an error naming it and why (its parameters, the
 * standard's, are not read: their unused-parameter warnings are off from here on). */
#define REFUSED(NAME, WHY, ...)                                                              \
    fmi2Status NAME(__VA_ARGS__) { REFUSE(#NAME, WHY); }
#define NO_ME "model exchange is not supported"
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#define NO_STATE "not provided (canGetAndSetFMUstate is false)"
#define NO_SERIALIZING "not provided (canSerializeFMUstate is false)"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    REQUIRE(c);
    CALL(avis_fmu_set_debug_logging(BASE, "fmi2SetDebugLogging", loggingOn, nCategories,
                                    categories));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;  /* everything is compiled in: no resource is read */
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    const char *name = instanceName ? instanceName : "";
    const char *problem = NULL;
    if (fmuType != fmi2CoSimulation)
        problem = "fmi2Instantiate: this FMU supports co-simulation only";
    else if (!fmuGUID || strcmp(fmuGUID, AVIS_COMPONENT.token()) != 0)
        problem = "fmi2Instantiate: the GUID does not match this FMU's modelDescription.xml";
    if (problem) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", problem);
        return NULL;
    }
    fmu2 *fmu = calloc(1, sizeof *fmu);
    if (!fmu) return NULL;
    fmu->base.emit = emit;
    fmu->logger = functions->logger;
    fmu->env = functions->componentEnvironment;
    fmu->name = malloc(strlen(name) + 1);
    if (!fmu->name) { free(fmu); return NULL; }
    memcpy(fmu->name, name, strlen(name) + 1);
    if (avis_fmu_start(&fmu->base, "fmi2Instantiate", name, loggingOn) != AVIS_FMU_OK) {
        free(fmu->name);
        free(fmu);
        return NULL;
    }
    return fmu;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    avis_fmu_stop(BASE);
    free(FMU->name);
    free(FMU);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    REQUIRE(c);
    CALL(avis_fmu_set_start_time(BASE, startTime, "fmi2SetupExperiment"));
}

/* A step of the life cycle: the component's own. */
#define LIFE_CYCLE(NAME, STEP) \
    fmi2Status NAME(fmi2Component c) { REQUIRE(c); CALL(AVIS_COMPONENT.STEP(BASE->core)); }
LIFE_CYCLE(fmi2EnterInitializationMode, enter_initialization)
LIFE_CYCLE(fmi2ExitInitializationMode, exit_initialization)
LIFE_CYCLE(fmi2Terminate, terminate)
LIFE_CYCLE(fmi2Reset, reset)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    REQUIRE(c);
    CALL(avis_fmu_get(BASE, "fmi2GetReal", vr, nvr, value, nvr, 0));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    REQUIRE(c);
    CALL(avis_fmu_set(BASE, "fmi2SetReal", vr, nvr, value, nvr, 0));
}

#define NO_VARIABLES(function, kind)                                                         \
    (void)vr; (void)value;                                                                    \
    REQUIRE(c);                                                                               \
    CALL(avis_fmu_no_variables(BASE, function, nvr, kind));

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) { NO_VARIABLES("fmi2GetInteger", "Integer") }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) { NO_VARIABLES("fmi2GetBoolean", "Boolean") }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) { NO_VARIABLES("fmi2GetString", "String") }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) { NO_VARIABLES("fmi2SetInteger", "Integer") }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) { NO_VARIABLES("fmi2SetBoolean", "Boolean") }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) { NO_VARIABLES("fmi2SetString", "String") }

/* FMU state (the component's; the sampled source keeps none) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    REQUIRE(c);
    CALL(avis_fmu_get_state(BASE, "fmi2GetFMUstate", NO_STATE, state));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    REQUIRE(c);
    CALL(avis_fmu_set_state(BASE, "fmi2SetFMUstate", NO_STATE, state));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    REQUIRE(c);
    CALL(avis_fmu_free_state(BASE, "fmi2FreeFMUstate", NO_STATE, state));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    REQUIRE(c);
    CALL(avis_fmu_serialized_size(BASE, "fmi2SerializedFMUstateSize", NO_SERIALIZING, state,
                                  size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                 size_t size) {
    REQUIRE(c);
    CALL(avis_fmu_serialize(BASE, "fmi2SerializeFMUstate", NO_SERIALIZING, state, serialized,
                            size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    REQUIRE(c);
    CALL(avis_fmu_deserialize(BASE, "fmi2DeSerializeFMUstate", NO_SERIALIZING, serialized,
                              size, state));
}

REFUSED(fmi2GetDirectionalDerivative, "not provided (providesDirectionalDerivative is false)",
        fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
        const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[],
        fmi2Real dvUnknown[])

/* Model exchange is not supported. */
REFUSED(fmi2EnterEventMode, NO_ME, fmi2Component c)
REFUSED(fmi2NewDiscreteStates, NO_ME, fmi2Component c, fmi2EventInfo *info)
REFUSED(fmi2EnterContinuousTimeMode, NO_ME, fmi2Component c)
REFUSED(fmi2CompletedIntegratorStep, NO_ME,
        fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
        fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
REFUSED(fmi2SetTime, NO_ME, fmi2Component c, fmi2Real time)
REFUSED(fmi2SetContinuousStates, NO_ME, fmi2Component c, const fmi2Real x[], size_t nx)
REFUSED(fmi2GetDerivatives, NO_ME, fmi2Component c, fmi2Real derivatives[], size_t nx)
REFUSED(fmi2GetEventIndicators, NO_ME, fmi2Component c, fmi2Real eventIndicators[], size_t ni)
REFUSED(fmi2GetContinuousStates, NO_ME, fmi2Component c, fmi2Real x[], size_t nx)
REFUSED(fmi2GetNominalsOfContinuousStates, NO_ME, fmi2Component c, fmi2Real x_nominal[], size_t nx)

/* Co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    CALL(avis_fmu_refuse(BASE, "fmi2SetRealInputDerivatives",
                         AVIS_COMPONENT.no_input_derivatives));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    CALL(avis_fmu_refuse(BASE, "fmi2GetRealOutputDerivatives",
                         AVIS_COMPONENT.no_output_derivatives));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE(c);
    CALL(AVIS_COMPONENT.do_step(BASE->core, currentCommunicationPoint, communicationStepSize));
}

REFUSED(fmi2CancelStep, "steps are never asynchronous here", fmi2Component c)

REFUSED(fmi2GetStatus, "steps are never asynchronous here",
        fmi2Component c, const fmi2StatusKind s, fmi2Status *value)

/* The one status of its type that is provided: KIND, whose value is VALUE. */
#define ONE_STATUS(NAME, TYPE, KIND, VALUE)                                                  \
    fmi2Status NAME(fmi2Component c, const fmi2StatusKind s, TYPE *value) {                   \
        REQUIRE(c && value);                                                                  \
        if (s != KIND) { REFUSE(#NAME, "only " #KIND " is provided"); }                       \
        *value = VALUE;                                                                       \
        return fmi2OK;                                                                        \
    }
ONE_STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, AVIS_COMPONENT.time(BASE->core))
ONE_STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, fmi2False)

REFUSED(fmi2GetIntegerStatus, "not provided",
        fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)

REFUSED(fmi2GetStringStatus, "not provided",
        fmi2Component c, const fmi2StatusKind s, fmi2String *value)
