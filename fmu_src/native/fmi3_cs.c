/* FMI 3.0 co-simulation interface of every avis native FMU: the standard's signatures over
 * the FMI layer (avis_fmu.c) and the FMU's component (AVIS_COMPONENT: the model core of
 * plant and controller FMUs, or the sampled source).
 *
 * Float64 scalars only (value references as in the FMI 2 FMU; the independent variable
 * `time` has the value reference after the component's last variable). No event mode, no
 * intermediate update, no clocks: those functions answer fmi3Error. Errors are always
 * passed to the logger (category logStatusError); other categories only with logging on.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "avis_fmu.h"

typedef struct {
    avis_fmu base;  /* first: an avis_fmu * is an fmu3 * */
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
} fmu3;

static void emit(const avis_fmu *base, int status, const char *category, const char *message) {
    const fmu3 *fmu = (const fmu3 *)base;
    if (fmu->logger) fmu->logger(fmu->env, (fmi3Status)status, category, message);
}

#define FMU ((fmu3 *)instance)
#define BASE (&FMU->base)
#define REQUIRE(c) do { if (!(c)) return fmi3Error; } while (0)
#define CALL(expr) return (fmi3Status)(expr)
/* A function this FMU does not provide: an error naming it and why (its parameters, the
 * standard's, are not read: their unused-parameter warnings are off from here on). */
#define REFUSED(NAME, WHY, ...)                                                              \
    fmi3Status NAME(__VA_ARGS__) {                                                            \
        REQUIRE(instance);                                                                    \
        return refuse(instance, #NAME, WHY);                                                  \
    }
#define NO_ME "model exchange is not supported"
#define NO_CLOCKS "this FMU has no clocks"
#define NO_DEPENDENCIES "not provided (the dependencies are in modelDescription.xml)"
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

static fmi3Status refuse(fmi3Instance instance, const char *function, const char *why) {
    return (fmi3Status)avis_fmu_refuse(BASE, function, why);
}

/* A message before there is an instance. */
static fmi3Instance no_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                const char *message) {
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", message);
    return NULL;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    REQUIRE(instance);
    CALL(avis_fmu_set_debug_logging(BASE, "fmi3SetDebugLogging", loggingOn, nCategories,
                                    categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    return no_instance(instanceEnvironment, logMessage,
                       "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, AVIS_COMPONENT.token()) != 0)
        return no_instance(instanceEnvironment, logMessage,
                           "fmi3InstantiateCoSimulation: the instantiation token does not "
                           "match this FMU's modelDescription.xml");
    if (eventModeUsed)
        return no_instance(instanceEnvironment, logMessage,
                           "fmi3InstantiateCoSimulation: event mode is not supported "
                           "(hasEventMode is false)");
    fmu3 *fmu = calloc(1, sizeof *fmu);
    if (!fmu) return NULL;
    fmu->base.emit = emit;
    fmu->logger = logMessage;
    fmu->env = instanceEnvironment;
    if (avis_fmu_start(&fmu->base, "fmi3InstantiateCoSimulation", instanceName, loggingOn)
        != AVIS_FMU_OK) {
        free(fmu);
        return NULL;
    }
    return fmu;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return no_instance(instanceEnvironment, logMessage,
                       "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    avis_fmu_stop(BASE);
    free(FMU);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    REQUIRE(instance);
    const int status = avis_fmu_set_start_time(BASE, startTime, "fmi3EnterInitializationMode");
    if (status != AVIS_FMU_OK) return (fmi3Status)status;
    CALL(AVIS_COMPONENT.enter_initialization(BASE->core));
}

/* A step of the life cycle: the component's own. */
#define LIFE_CYCLE(NAME, STEP)                                                               \
    fmi3Status NAME(fmi3Instance instance) {                                                  \
        REQUIRE(instance);                                                                    \
        CALL(AVIS_COMPONENT.STEP(BASE->core));                                                \
    }
LIFE_CYCLE(fmi3ExitInitializationMode, exit_initialization)

REFUSED(fmi3EnterEventMode, "event mode is not supported", fmi3Instance instance)

LIFE_CYCLE(fmi3Terminate, terminate)
LIFE_CYCLE(fmi3Reset, reset)

/* ------------------------------------------------------------------------- Float64 */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    REQUIRE(instance);
    CALL(avis_fmu_get(BASE, "fmi3GetFloat64", valueReferences, nValueReferences, values,
                      nValues, 1));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    REQUIRE(instance);
    CALL(avis_fmu_set(BASE, "fmi3SetFloat64", valueReferences, nValueReferences, values,
                      nValues, 1));
}

/* ------------------------------------------------------------------------- other types */
#define NO_GET(NAME, TYPE, KIND)                                                             \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                    size_t nValueReferences, TYPE values[], size_t nValues) {                \
        (void)valueReferences; (void)values; (void)nValues;                                   \
        REQUIRE(instance);                                                                    \
        if (nValueReferences == 0) return fmi3OK;                                             \
        return refuse(instance, #NAME, "this FMU has no " KIND " variables");               \
    }
#define NO_SET(NAME, TYPE, KIND)                                                             \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],       \
                    size_t nValueReferences, const TYPE values[], size_t nValues) {          \
        (void)valueReferences; (void)values; (void)nValues;                                   \
        REQUIRE(instance);                                                                    \
        if (nValueReferences == 0) return fmi3OK;                                             \
        return refuse(instance, #NAME, "this FMU has no " KIND " variables");               \
    }

NO_GET(fmi3GetFloat32, fmi3Float32, "Float32")
NO_GET(fmi3GetInt8, fmi3Int8, "Int8")
NO_GET(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_GET(fmi3GetInt16, fmi3Int16, "Int16")
NO_GET(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_GET(fmi3GetInt32, fmi3Int32, "Int32")
NO_GET(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_GET(fmi3GetInt64, fmi3Int64, "Int64")
NO_GET(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_GET(fmi3GetBoolean, fmi3Boolean, "Boolean")
NO_GET(fmi3GetString, fmi3String, "String")
NO_SET(fmi3SetFloat32, fmi3Float32, "Float32")
NO_SET(fmi3SetInt8, fmi3Int8, "Int8")
NO_SET(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_SET(fmi3SetInt16, fmi3Int16, "Int16")
NO_SET(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_SET(fmi3SetInt32, fmi3Int32, "Int32")
NO_SET(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_SET(fmi3SetInt64, fmi3Int64, "Int64")
NO_SET(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_SET(fmi3SetBoolean, fmi3Boolean, "Boolean")
NO_SET(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    REQUIRE(instance);
    if (nValueReferences == 0) return fmi3OK;
    return refuse(instance, "fmi3GetBinary", "this FMU has no Binary variables");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    REQUIRE(instance);
    if (nValueReferences == 0) return fmi3OK;
    return refuse(instance, "fmi3SetBinary", "this FMU has no Binary variables");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)values;
    REQUIRE(instance);
    if (nValueReferences == 0) return fmi3OK;
    return refuse(instance, "fmi3GetClock", "this FMU has no clocks");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)values;
    REQUIRE(instance);
    if (nValueReferences == 0) return fmi3OK;
    return refuse(instance, "fmi3SetClock", "this FMU has no clocks");
}

/* ------------------------------------------------------------------------- dependencies */
REFUSED(fmi3GetNumberOfVariableDependencies, NO_DEPENDENCIES,
        fmi3Instance instance, fmi3ValueReference valueReference, size_t *nDependencies)

REFUSED(fmi3GetVariableDependencies, NO_DEPENDENCIES,
        fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
        fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
        fmi3DependencyKind dependencyKinds[], size_t nDependencies)

/* ------------------------------------------------------------------------- FMU state */
/* The component's; the sampled source keeps none. */
#define NO_STATE "not provided (canGetAndSetFMUState and canSerializeFMUState are false)"

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    REQUIRE(instance);
    CALL(avis_fmu_get_state(BASE, "fmi3GetFMUState", NO_STATE, FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    REQUIRE(instance);
    CALL(avis_fmu_set_state(BASE, "fmi3SetFMUState", NO_STATE, FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    REQUIRE(instance);
    CALL(avis_fmu_free_state(BASE, "fmi3FreeFMUState", NO_STATE, FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    REQUIRE(instance);
    CALL(avis_fmu_serialized_size(BASE, "fmi3SerializedFMUStateSize", NO_STATE, FMUState,
                                  size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    REQUIRE(instance);
    CALL(avis_fmu_serialize(BASE, "fmi3SerializeFMUState", NO_STATE, FMUState,
                            (char *)serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    REQUIRE(instance);
    CALL(avis_fmu_deserialize(BASE, "fmi3DeserializeFMUState", NO_STATE,
                              (const char *)serializedState, size, FMUState));
}

/* ------------------------------------------------------------------------- not provided */
REFUSED(fmi3GetDirectionalDerivative, "not provided",
        fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
        fmi3Float64 sensitivity[], size_t nSensitivity)

REFUSED(fmi3GetAdjointDerivative, "not provided",
        fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
        fmi3Float64 sensitivity[], size_t nSensitivity)

REFUSED(fmi3EnterConfigurationMode, AVIS_COMPONENT.no_configuration, fmi3Instance instance)

REFUSED(fmi3ExitConfigurationMode, "not in configuration mode", fmi3Instance instance)

/* Clocks (the functions' first three parameters) */
#define CLOCKS fmi3Instance instance, const fmi3ValueReference valueReferences[], \
    size_t nValueReferences
REFUSED(fmi3GetIntervalDecimal, NO_CLOCKS, CLOCKS, fmi3Float64 intervals[],
        fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetIntervalFraction, NO_CLOCKS, CLOCKS, fmi3UInt64 counters[],
        fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetShiftDecimal, NO_CLOCKS, CLOCKS, fmi3Float64 shifts[])
REFUSED(fmi3GetShiftFraction, NO_CLOCKS, CLOCKS, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
REFUSED(fmi3SetIntervalDecimal, NO_CLOCKS, CLOCKS, const fmi3Float64 intervals[])
REFUSED(fmi3SetIntervalFraction, NO_CLOCKS, CLOCKS, const fmi3UInt64 counters[],
        const fmi3UInt64 resolutions[])
REFUSED(fmi3SetShiftDecimal, NO_CLOCKS, CLOCKS, const fmi3Float64 shifts[])
REFUSED(fmi3SetShiftFraction, NO_CLOCKS, CLOCKS, const fmi3UInt64 counters[],
        const fmi3UInt64 resolutions[])

REFUSED(fmi3EvaluateDiscreteStates, "event mode is not supported", fmi3Instance instance)

REFUSED(fmi3UpdateDiscreteStates, "event mode is not supported",
        fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
        fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
        fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
        fmi3Float64 *nextEventTime)

/* Model exchange */
REFUSED(fmi3EnterContinuousTimeMode, NO_ME, fmi3Instance instance)
REFUSED(fmi3CompletedIntegratorStep, NO_ME,
        fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
        fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
REFUSED(fmi3SetTime, NO_ME, fmi3Instance instance, fmi3Float64 time)
REFUSED(fmi3SetContinuousStates, NO_ME,
        fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates)
REFUSED(fmi3GetContinuousStateDerivatives, NO_ME,
        fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates)
REFUSED(fmi3GetEventIndicators, NO_ME,
        fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
REFUSED(fmi3GetContinuousStates, NO_ME,
        fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
REFUSED(fmi3GetNominalsOfContinuousStates, NO_ME,
        fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    REQUIRE(instance && nEventIndicators);
    *nEventIndicators = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    REQUIRE(instance && nContinuousStates);
    *nContinuousStates = 0;
    return fmi3OK;
}

/* ------------------------------------------------------------------------- co-simulation */
REFUSED(fmi3EnterStepMode, "event mode is not supported: the FMU is in step mode after "
        "fmi3ExitInitializationMode", fmi3Instance instance)

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)orders; (void)values; (void)nValues;
    REQUIRE(instance);
    if (nValueReferences == 0) return fmi3OK;
    return refuse(instance, "fmi3GetOutputDerivatives", AVIS_COMPONENT.no_output_derivatives);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE(instance);
    const int status = AVIS_COMPONENT.do_step(BASE->core, currentCommunicationPoint,
                                              communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = AVIS_COMPONENT.time(BASE->core);
    return (fmi3Status)status;
}

REFUSED(fmi3ActivateModelPartition, "scheduled execution is not supported",
        fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime)
