/* FMI 2.0 co-simulation interface of an avis sampled-source FMU: an adapter over
 * avis_source.c. Real outputs only, no inputs, no parameters; every other type answers
 * fmi2Error unless the call is empty. Errors are always passed to the logger (category
 * logStatusError).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "avis_source.h"

extern const avis_source_data AVIS_SOURCE;

typedef struct {
    avis_source *core;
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

static void log_adapter(void *env, int status, const char *category, const char *message) {
    fmu2 *fmu = env;
    if (fmu->logger) pass_message(fmu->logger, fmu->env, fmu->name, status, category, message);
}

#define FMU ((fmu2 *)c)
#define CORE (FMU->core)
#define REQUIRE(c) do { if (!(c)) return fmi2Error; } while (0)

static fmi2Status refuse(fmi2Component c, const char *function, const char *why) {
    avis_source_log(CORE, AVIS_SOURCE_ERROR, "logStatusError", "%s: %s", function, why);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    REQUIRE(c);
    for (size_t k = 0; k < nCategories; k++)
        if (!categories[k] || strcmp(categories[k], "logStatusError") != 0) {
            avis_source_log(CORE, AVIS_SOURCE_ERROR, "logStatusError", "fmi2SetDebugLogging: "
                            "unknown log category %s (known: logStatusError)",
                            categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    avis_source_set_logging(CORE, loggingOn);
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;  /* the samples are compiled in: no resource is read */
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, AVIS_SOURCE.token) != 0) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", "fmi2Instantiate: the GUID does not match this FMU's "
                     "modelDescription.xml");
        return NULL;
    }
    fmu2 *fmu = calloc(1, sizeof *fmu);
    if (!fmu) return NULL;
    fmu->logger = functions->logger;
    fmu->env = functions->componentEnvironment;
    fmu->name = malloc(strlen(name) + 1);
    if (!fmu->name) { free(fmu); return NULL; }
    memcpy(fmu->name, name, strlen(name) + 1);
    fmu->core = avis_source_new(&AVIS_SOURCE, log_adapter, fmu);
    if (!fmu->core) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", "fmi2Instantiate: out of memory");
        free(fmu->name);
        free(fmu);
        return NULL;
    }
    avis_source_set_logging(fmu->core, loggingOn);
    return fmu;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    avis_source_free(CORE);
    free(FMU->name);
    free(FMU);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    REQUIRE(c);
    return (fmi2Status)avis_source_set_start_time(CORE, startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_source_enter_initialization(CORE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_source_exit_initialization(CORE);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_source_terminate(CORE);
}

fmi2Status fmi2Reset(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_source_reset(CORE);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value);
    return (fmi2Status)avis_source_get(CORE, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    (void)vr; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2SetReal", "this FMU has outputs only: nothing can be set");
}

#define NO_VARIABLES(function, kind)                                                         \
    REQUIRE(c);                                                                               \
    (void)vr; (void)value;                                                                    \
    if (nvr == 0) return fmi2OK;                                                              \
    return refuse(c, function, "this FMU has no " kind " variables");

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

#define NOT_PROVIDED(function, why)                                                          \
    REQUIRE(c);                                                                               \
    return refuse(c, function, why);

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)state; NOT_PROVIDED("fmi2GetFMUstate", "not provided (canGetAndSetFMUstate is false)")
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    (void)state; NOT_PROVIDED("fmi2SetFMUstate", "not provided (canGetAndSetFMUstate is false)")
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)state; NOT_PROVIDED("fmi2FreeFMUstate", "not provided (canGetAndSetFMUstate is false)")
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)state; (void)size;
    NOT_PROVIDED("fmi2SerializedFMUstateSize", "not provided (canSerializeFMUstate is false)")
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                 size_t size) {
    (void)state; (void)serialized; (void)size;
    NOT_PROVIDED("fmi2SerializeFMUstate", "not provided (canSerializeFMUstate is false)")
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    (void)serialized; (void)size; (void)state;
    NOT_PROVIDED("fmi2DeSerializeFMUstate", "not provided (canSerializeFMUstate is false)")
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    NOT_PROVIDED("fmi2GetDirectionalDerivative",
                 "not provided (providesDirectionalDerivative is false)")
}

/* Model exchange is not supported. */
#define NO_ME(function) NOT_PROVIDED(function, "model exchange is not supported")
fmi2Status fmi2EnterEventMode(fmi2Component c) { NO_ME("fmi2EnterEventMode") }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    (void)info; NO_ME("fmi2NewDiscreteStates")
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { NO_ME("fmi2EnterContinuousTimeMode") }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    NO_ME("fmi2CompletedIntegratorStep")
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { (void)time; NO_ME("fmi2SetTime") }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx; NO_ME("fmi2SetContinuousStates")
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx; NO_ME("fmi2GetDerivatives")
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni; NO_ME("fmi2GetEventIndicators")
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx; NO_ME("fmi2GetContinuousStates")
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx; NO_ME("fmi2GetNominalsOfContinuousStates")
}

/* Co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2SetRealInputDerivatives", "this FMU has no inputs");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2GetRealOutputDerivatives", "output derivatives are not provided "
                  "(maxOutputDerivativeOrder is 0; the rates are outputs of their own)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE(c);
    return (fmi2Status)avis_source_do_step(CORE, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    NOT_PROVIDED("fmi2CancelStep", "steps are never asynchronous here")
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    NOT_PROVIDED("fmi2GetStatus", "steps are never asynchronous here")
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    REQUIRE(c && value);
    if (s == fmi2LastSuccessfulTime) {
        *value = avis_source_time(CORE);
        return fmi2OK;
    }
    return refuse(c, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is provided");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    NOT_PROVIDED("fmi2GetIntegerStatus", "not provided")
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    REQUIRE(c && value);
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return refuse(c, "fmi2GetBooleanStatus", "only fmi2Terminated is provided");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    NOT_PROVIDED("fmi2GetStringStatus", "not provided")
}
