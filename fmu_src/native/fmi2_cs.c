/* FMI 2.0 co-simulation interface of an avis native FMU: an adapter over avis_model.c.
 *
 * Only Real variables exist; every other type answers fmi2Error unless the call is empty.
 * Errors are always passed to the logger (category logStatusError); the other categories
 * (logStatusWarning, logAll) only with logging on.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "avis_model.h"

extern const avis_model_data AVIS_MODEL;

static const char *const CATEGORIES[] = {"logStatusError", "logStatusWarning", "logAll"};
#define N_CATEGORIES 3

typedef struct {
    avis_instance *core;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char *name;
    int enabled[N_CATEGORIES];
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
    if (!fmu->logger) return;
    if (status < AVIS_ERROR) {
        int on = 0;
        for (int i = 0; i < N_CATEGORIES; i++)
            if (fmu->enabled[i] && strcmp(category, CATEGORIES[i]) == 0) on = 1;
        if (!on) return;
    }
    pass_message(fmu->logger, fmu->env, fmu->name, status, category, message);
}

#define FMU ((fmu2 *)c)
#define CORE (FMU->core)
#define REQUIRE(c) do { if (!(c)) return fmi2Error; } while (0)

static fmi2Status refuse(fmi2Component c, const char *function, const char *why) {
    avis_log(CORE, AVIS_ERROR, "logStatusError", "%s: %s", function, why);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    REQUIRE(c);
    if (nCategories == 0) {
        for (int i = 0; i < N_CATEGORIES; i++) FMU->enabled[i] = loggingOn;
    }
    for (size_t k = 0; k < nCategories; k++) {
        int found = 0;
        for (int i = 0; i < N_CATEGORIES; i++)
            if (categories[k] && strcmp(categories[k], CATEGORIES[i]) == 0) {
                FMU->enabled[i] = loggingOn;
                found = 1;
            }
        if (!found) {
            avis_log(CORE, AVIS_ERROR, "logStatusError", "fmi2SetDebugLogging: unknown log "
                     "category %s (known: logStatusError, logStatusWarning, logAll)",
                     categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    int any = 0;
    for (int i = 0; i < N_CATEGORIES; i++) any |= FMU->enabled[i];
    avis_set_logging(CORE, loggingOn && any);
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, AVIS_MODEL.token) != 0) {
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
    for (int i = 0; i < N_CATEGORIES; i++) fmu->enabled[i] = loggingOn;
    fmu->core = avis_new(&AVIS_MODEL, log_adapter, fmu, name);
    if (!fmu->core) {
        pass_message(functions->logger, functions->componentEnvironment, name, fmi2Error,
                     "logStatusError", "fmi2Instantiate: out of memory, or the start values do "
                     "not make a model (see the message before)");
        free(fmu->name);
        free(fmu);
        return NULL;
    }
    avis_set_logging(fmu->core, loggingOn);
    return fmu;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    avis_free(CORE);
    free(FMU->name);
    free(FMU);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    REQUIRE(c);
    if (!isfinite(startTime)) return refuse(c, "fmi2SetupExperiment", "startTime is not finite");
    avis_set_start_time(CORE, startTime);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_enter_initialization(CORE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_exit_initialization(CORE);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    REQUIRE(c);
    return (fmi2Status)avis_terminate(CORE);
}

fmi2Status fmi2Reset(fmi2Component c) {
    REQUIRE(c);
    avis_reset(CORE);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value);
    return (fmi2Status)avis_get(CORE, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value);
    return (fmi2Status)avis_set(CORE, vr, nvr, value);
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

/* FMU state: x, time, every value, the delay line and the mode. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    REQUIRE(c && state);
    avis_state *s = avis_get_state(CORE, (avis_state *)*state);
    if (!s) return refuse(c, "fmi2GetFMUstate", "out of memory");
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    REQUIRE(c);
    if (!state) return refuse(c, "fmi2SetFMUstate", "no state given");
    return (fmi2Status)avis_set_state(CORE, (const avis_state *)state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    REQUIRE(c);
    if (state) {
        avis_free_state((avis_state *)*state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    REQUIRE(c && size);
    if (!state) return refuse(c, "fmi2SerializedFMUstateSize", "no state given");
    *size = avis_serialized_size(CORE, (const avis_state *)state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                 size_t size) {
    REQUIRE(c);
    if (!state) return refuse(c, "fmi2SerializeFMUstate", "no state given");
    return (fmi2Status)avis_serialize(CORE, (const avis_state *)state, serialized, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    REQUIRE(c && state);
    avis_state *s = avis_deserialize(CORE, serialized, size);
    if (!s) return fmi2Error;
    avis_free_state((avis_state *)*state);
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    REQUIRE(c);
    return refuse(c, "fmi2GetDirectionalDerivative", "not provided "
                  "(providesDirectionalDerivative is false)");
}

/* Model exchange is not supported. */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    REQUIRE(c);
    return refuse(c, "fmi2EnterEventMode", "model exchange is not supported");
}
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    (void)info;
    REQUIRE(c);
    return refuse(c, "fmi2NewDiscreteStates", "model exchange is not supported");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    REQUIRE(c);
    return refuse(c, "fmi2EnterContinuousTimeMode", "model exchange is not supported");
}
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    REQUIRE(c);
    return refuse(c, "fmi2CompletedIntegratorStep", "model exchange is not supported");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    REQUIRE(c);
    return refuse(c, "fmi2SetTime", "model exchange is not supported");
}
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    REQUIRE(c);
    return refuse(c, "fmi2SetContinuousStates", "model exchange is not supported");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx;
    REQUIRE(c);
    return refuse(c, "fmi2GetDerivatives", "model exchange is not supported");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni;
    REQUIRE(c);
    return refuse(c, "fmi2GetEventIndicators", "model exchange is not supported");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    REQUIRE(c);
    return refuse(c, "fmi2GetContinuousStates", "model exchange is not supported");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx;
    REQUIRE(c);
    return refuse(c, "fmi2GetNominalsOfContinuousStates", "model exchange is not supported");
}

/* Co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2SetRealInputDerivatives", "input derivatives are not used "
                  "(canInterpolateInputs is false: the inputs are held over a step)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    REQUIRE(c);
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2GetRealOutputDerivatives", "output derivatives are not provided "
                  "(maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE(c);
    return (fmi2Status)avis_do_step(CORE, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    REQUIRE(c);
    return refuse(c, "fmi2CancelStep", "steps are never asynchronous here");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    REQUIRE(c);
    return refuse(c, "fmi2GetStatus", "steps are never asynchronous here");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    REQUIRE(c && value);
    if (s == fmi2LastSuccessfulTime) {
        *value = avis_time(CORE);
        return fmi2OK;
    }
    return refuse(c, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is provided");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    REQUIRE(c);
    return refuse(c, "fmi2GetIntegerStatus", "not provided");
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
    REQUIRE(c);
    return refuse(c, "fmi2GetStringStatus", "not provided");
}
