/* fmi3_functions.c: the FMI 3.0 functions (co-simulation and model exchange) of a model of the
 * version-neutral core (fmu_core.h): each turns the standard's types into the core's and calls
 * FMU_MODEL. A function the model lacks is refused with an error naming it; every variable is a
 * scalar (one value per value reference). */
#include <stdlib.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

const int FMU_FMI_VERSION = 3;

#define I ((const FmuHost *)instance)

/* refuse the call without an instance, or if the model lacks the function */
#define DISPATCH(function, name)                                                                \
    if (!instance) return fmi3Error;                                                            \
    if (!FMU_MODEL.function) return (fmi3Status)fmu_unsupported(I, name)

/* ... and an array argument that is NULL while values are asked for */
#define DISPATCH_ARRAYS(function, name, n, a, b)                                                \
    DISPATCH(function, name);                                                                   \
    if ((n) > 0 && (!(a) || !(b))) return null_argument(instance, name)

static fmi3Status null_argument(fmi3Instance instance, const char *function) {
    fmu_logf(I, FMU_ERROR, "%s: an array or pointer argument is NULL", function);
    return fmi3Error;
}

static void logger(const FmuHost *host, FmuStatus status, const char *category, const char *message) {
    ((fmi3LogMessageCallback)host->logger)(host->environment, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

static fmi3Instance instantiate(FmuInterface interface, fmi3String instanceName, fmi3String instantiationToken,
                                fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage) {
    FmuHost host = {0};
    if (logMessage) {
        host.log = logger;
        host.logger = (void (*)(void))logMessage;
        host.environment = instanceEnvironment;
    }
    host.instance_name = (char *)(instanceName ? instanceName : "");
    host.logging_on = loggingOn;
    char *resources = fmu_path_of_uri(resourcePath); /* a plain path; a stray file: URI is accepted too */
    void *created = FMU_MODEL.instantiate(&host, interface, instantiationToken, resources, visible);
    free(resources);
    return created;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return instantiate(FMU_MODEL_EXCHANGE, instanceName, instantiationToken, resourcePath, visible, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)eventModeUsed, (void)earlyReturnAllowed, (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables, (void)intermediateUpdate;
    return instantiate(FMU_CO_SIMULATION, instanceName, instantiationToken, resourcePath, visible, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU does not support scheduled execution");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (instance) FMU_MODEL.free_instance(instance);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    DISPATCH(set_debug_logging, "fmi3SetDebugLogging");
    return (fmi3Status)FMU_MODEL.set_debug_logging(instance, loggingOn, categories ? nCategories : 0, categories);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    DISPATCH(enter_initialization_mode, "fmi3EnterInitializationMode");
    if (FMU_MODEL.setup_experiment) {
        FmuStatus status = FMU_MODEL.setup_experiment(instance, toleranceDefined, tolerance, startTime,
                                                      stopTimeDefined, stopTime);
        if (status > FMU_WARNING) return (fmi3Status)status;
    }
    return (fmi3Status)FMU_MODEL.enter_initialization_mode(instance);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    DISPATCH(exit_initialization_mode, "fmi3ExitInitializationMode");
    return (fmi3Status)FMU_MODEL.exit_initialization_mode(instance);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    DISPATCH(terminate, "fmi3Terminate");
    return (fmi3Status)FMU_MODEL.terminate(instance);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    DISPATCH(reset, "fmi3Reset");
    return (fmi3Status)FMU_MODEL.reset(instance);
}

/* ------------------------------------------------------------------------------ variables */

static fmi3Status not_scalar(fmi3Instance instance, const char *function, size_t nValues, size_t nvr) {
    fmu_logf(I, FMU_ERROR, "%s: %zu values for %zu value references (this FMU has scalar variables only)", function,
             nValues, nvr);
    return fmi3Error;
}

#define ACCESSORS(Name, ctype, get, set)                                                                          \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[],   \
                             size_t nValues) {                                                                    \
        DISPATCH_ARRAYS(get, "fmi3Get" #Name, nvr, vr, values);                                                   \
        if (nValues != nvr) return not_scalar(instance, "fmi3Get" #Name, nValues, nvr);                           \
        return (fmi3Status)FMU_MODEL.get(instance, vr, nvr, values);                                              \
    }                                                                                                             \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                    \
                             const ctype values[], size_t nValues) {                                              \
        DISPATCH_ARRAYS(set, "fmi3Set" #Name, nvr, vr, values);                                                   \
        if (nValues != nvr) return not_scalar(instance, "fmi3Set" #Name, nValues, nvr);                           \
        return (fmi3Status)FMU_MODEL.set(instance, vr, nvr, values);                                              \
    }
ACCESSORS(Float64, fmi3Float64, get_float64, set_float64)
ACCESSORS(Int32, fmi3Int32, get_int32, set_int32)
ACCESSORS(Int64, fmi3Int64, get_int64, set_int64)
ACCESSORS(UInt64, fmi3UInt64, get_uint64, set_uint64)
ACCESSORS(Boolean, fmi3Boolean, get_boolean, set_boolean)
ACCESSORS(String, fmi3String, get_string, set_string)

/* ------------------------------------------------------------------------------ FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    DISPATCH_ARRAYS(get_state, "fmi3GetFMUState", 1, state, state);
    return (fmi3Status)FMU_MODEL.get_state(instance, state);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    DISPATCH(set_state, "fmi3SetFMUState");
    return (fmi3Status)FMU_MODEL.set_state(instance, state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    DISPATCH_ARRAYS(free_state, "fmi3FreeFMUState", 1, state, state);
    return (fmi3Status)FMU_MODEL.free_state(instance, state);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    DISPATCH_ARRAYS(serialized_size, "fmi3SerializedFMUStateSize", 1, size, size);
    return (fmi3Status)FMU_MODEL.serialized_size(instance, state, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    DISPATCH_ARRAYS(serialize, "fmi3SerializeFMUState", size, bytes, bytes);
    return (fmi3Status)FMU_MODEL.serialize(instance, state, bytes, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    DISPATCH_ARRAYS(deserialize, "fmi3DeserializeFMUState", 1, state, size == 0 || bytes);
    return (fmi3Status)FMU_MODEL.deserialize(instance, bytes, size, state);
}

/* --------------------------------------------------------------------------- co-simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(do_step, "fmi3DoStep");
    bool event = false, terminate = false, early = false;
    FmuStatus status = FMU_MODEL.do_step(instance, currentCommunicationPoint, communicationStepSize, &event,
                                         &terminate, &early);
    if (eventHandlingNeeded) *eventHandlingNeeded = event;
    if (terminateSimulation) *terminateSimulation = terminate;
    if (earlyReturn) *earlyReturn = early;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = status <= FMU_WARNING ? currentCommunicationPoint + communicationStepSize
                                                    : currentCommunicationPoint;
    return (fmi3Status)status;
}

/* -------------------------------------------------------------------------- model exchange */

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    DISPATCH(enter_event_mode, "fmi3EnterEventMode");
    return (fmi3Status)FMU_MODEL.enter_event_mode(instance);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    DISPATCH(update_discrete_states, "fmi3UpdateDiscreteStates");
    bool again = false, terminate = false, nominals = false, values = false, defined = false;
    double next = 0.0;
    FmuStatus status = FMU_MODEL.update_discrete_states(instance, &again, &terminate, &nominals, &values, &defined,
                                                        &next);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = again;
    if (terminateSimulation) *terminateSimulation = terminate;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = nominals;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = values;
    if (nextEventTimeDefined) *nextEventTimeDefined = defined;
    if (nextEventTime) *nextEventTime = next;
    return (fmi3Status)status;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    DISPATCH(enter_continuous_time_mode, "fmi3EnterContinuousTimeMode");
    return (fmi3Status)FMU_MODEL.enter_continuous_time_mode(instance);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(completed_integrator_step, "fmi3CompletedIntegratorStep");
    bool event = false, terminate = false;
    FmuStatus status = FMU_MODEL.completed_integrator_step(instance, &event, &terminate);
    if (enterEventMode) *enterEventMode = event;
    if (terminateSimulation) *terminateSimulation = terminate;
    return (fmi3Status)status;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    DISPATCH(set_time, "fmi3SetTime");
    return (fmi3Status)FMU_MODEL.set_time(instance, time);
}

#define STATE_ARRAY(Name, function, qualifier)                                                       \
    fmi3Status fmi3##Name(fmi3Instance instance, qualifier fmi3Float64 x[], size_t n) {              \
        DISPATCH_ARRAYS(function, "fmi3" #Name, n, x, x);                                            \
        return (fmi3Status)FMU_MODEL.function(instance, x, n);                                       \
    }
STATE_ARRAY(SetContinuousStates, set_continuous_states, const)
STATE_ARRAY(GetContinuousStates, get_continuous_states, )
STATE_ARRAY(GetContinuousStateDerivatives, get_derivatives, )
STATE_ARRAY(GetEventIndicators, get_event_indicators, )
STATE_ARRAY(GetNominalsOfContinuousStates, get_nominals, )

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    DISPATCH_ARRAYS(number_of_continuous_states, "fmi3GetNumberOfContinuousStates", 1, nContinuousStates,
                    nContinuousStates);
    return (fmi3Status)FMU_MODEL.number_of_continuous_states(instance, nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    DISPATCH_ARRAYS(number_of_event_indicators, "fmi3GetNumberOfEventIndicators", 1, nEventIndicators,
                    nEventIndicators);
    return (fmi3Status)FMU_MODEL.number_of_event_indicators(instance, nEventIndicators);
}

/* ---------------------------------------------------------------- what no model provides */

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define FMI3_UNSUPPORTED(name, parameters) \
    fmi3Status fmi3##name parameters { return (fmi3Status)fmu_unsupported(I, "fmi3" #name); }
#include "fmi_unsupported.h"
#pragma GCC diagnostic pop
