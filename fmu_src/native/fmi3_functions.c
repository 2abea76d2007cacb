/* fmi3_functions.c: the FMI 3.0 functions (co-simulation and model exchange) of a model of the
 * version-neutral core (fmu_core.h): each turns the standard's types into the core's and calls
 * FMU_MODEL. A call is refused with an error naming it if the standard's state machine does not
 * allow it in the instance's state (the table below), or if the model lacks the function; every
 * variable is a scalar (one value per value reference). */
#include <stdlib.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

const int FMU_FMI_VERSION = 3;

#define I ((FmuHost *)instance)

/* The FMI 3.0 state machine (co-simulation without event mode, model exchange; no configuration
 * mode, no clocks): the states each function may be called in. Outputs have no value in the
 * Instantiated state: a model refuses their get there. */
#define ALLOWED_GET                                                                                         \
    (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_STEP | FMU_STEP_FAILED |   \
     FMU_TERMINATED | FMU_ERRORED)
#define ALLOWED_SET_FLOAT (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_STEP)
#define ALLOWED_SET_DISCRETE (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_EVENT | FMU_STEP)
#define ALLOWED_TERMINATE (FMU_EVENT | FMU_CONTINUOUS | FMU_STEP | FMU_STEP_FAILED)
#define ALLOWED_GET_STATE (FMU_ANY_STATE & ~FMU_ERRORED)
#define ALLOWED_MODEL_EVALUATION (FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_TERMINATED | FMU_ERRORED)

/* refuse the call without an instance, in a state that does not allow it, or if the model lacks the
 * function */
#define DISPATCH(function, name, allowed)                                                       \
    if (!instance) return fmi3Error;                                                            \
    if (!fmu_allowed(I, name, allowed)) return fmi3Error;                                       \
    if (!FMU_MODEL.function) return (fmi3Status)fmu_unsupported(I, name)

/* ... and an array argument that is NULL while values are asked for */
#define DISPATCH_ARRAYS(function, name, allowed, n, a, b)                                       \
    DISPATCH(function, name, allowed);                                                          \
    if ((n) > 0 && (!(a) || !(b))) return null_argument(instance, name)

/* the model's status, the instance moved on to `next` (FMU_SAME_STATE: kept) */
#define AFTER(status, next) ((fmi3Status)fmu_after(I, (status), (next), false))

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
    host.interface = interface;
    host.state = FMU_STATE_INSTANTIATED;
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
    DISPATCH(set_debug_logging, "fmi3SetDebugLogging", FMU_ANY_STATE);
    return AFTER(FMU_MODEL.set_debug_logging(instance, loggingOn, categories ? nCategories : 0, categories),
                 FMU_SAME_STATE);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    DISPATCH(enter_initialization_mode, "fmi3EnterInitializationMode", FMU_INSTANTIATED);
    if (FMU_MODEL.setup_experiment) {
        FmuStatus status = FMU_MODEL.setup_experiment(instance, toleranceDefined, tolerance, startTime,
                                                      stopTimeDefined, stopTime);
        if (status > FMU_WARNING) return AFTER(status, FMU_SAME_STATE);
    }
    I->time = startTime;
    return AFTER(FMU_MODEL.enter_initialization_mode(instance), FMU_STATE_INITIALIZATION);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    DISPATCH(exit_initialization_mode, "fmi3ExitInitializationMode", FMU_INITIALIZATION);
    return AFTER(FMU_MODEL.exit_initialization_mode(instance),
                 I->interface == FMU_MODEL_EXCHANGE ? FMU_STATE_EVENT : FMU_STATE_STEP);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    DISPATCH(terminate, "fmi3Terminate", ALLOWED_TERMINATE);
    return AFTER(FMU_MODEL.terminate(instance), FMU_STATE_TERMINATED);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    DISPATCH(reset, "fmi3Reset", FMU_ANY_STATE);
    FmuStatus status = FMU_MODEL.reset(instance);
    if (status <= FMU_WARNING) I->time = 0.0;
    return AFTER(status, FMU_STATE_INSTANTIATED);
}

/* ------------------------------------------------------------------------------ variables */

static fmi3Status not_scalar(fmi3Instance instance, const char *function, size_t nValues, size_t nvr) {
    fmu_logf(I, FMU_ERROR, "%s: %zu values for %zu value references (this FMU has scalar variables only)", function,
             nValues, nvr);
    return fmi3Error;
}

#define ACCESSORS(Name, ctype, get, set, settable)                                                                \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[],   \
                             size_t nValues) {                                                                    \
        DISPATCH_ARRAYS(get, "fmi3Get" #Name, ALLOWED_GET, nvr, vr, values);                                      \
        if (nValues != nvr) return not_scalar(instance, "fmi3Get" #Name, nValues, nvr);                           \
        return AFTER(FMU_MODEL.get(instance, vr, nvr, values), FMU_SAME_STATE);                                   \
    }                                                                                                             \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                    \
                             const ctype values[], size_t nValues) {                                              \
        DISPATCH_ARRAYS(set, "fmi3Set" #Name, settable, nvr, vr, values);                                         \
        if (nValues != nvr) return not_scalar(instance, "fmi3Set" #Name, nValues, nvr);                           \
        return AFTER(FMU_MODEL.set(instance, vr, nvr, values), FMU_SAME_STATE);                                   \
    }
ACCESSORS(Float64, fmi3Float64, get_float64, set_float64, ALLOWED_SET_FLOAT)
ACCESSORS(Int32, fmi3Int32, get_int32, set_int32, ALLOWED_SET_DISCRETE)
ACCESSORS(Int64, fmi3Int64, get_int64, set_int64, ALLOWED_SET_DISCRETE)
ACCESSORS(UInt64, fmi3UInt64, get_uint64, set_uint64, ALLOWED_SET_DISCRETE)
ACCESSORS(Boolean, fmi3Boolean, get_boolean, set_boolean, ALLOWED_SET_DISCRETE)
ACCESSORS(String, fmi3String, get_string, set_string, ALLOWED_SET_DISCRETE)

/* ------------------------------------------------------------------------------ FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    DISPATCH_ARRAYS(get_state, "fmi3GetFMUState", ALLOWED_GET_STATE, 1, state, state);
    return AFTER(fmu_get_state(I, state), FMU_SAME_STATE);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    DISPATCH(set_state, "fmi3SetFMUState", FMU_ANY_STATE);
    return AFTER(fmu_set_state(I, state), FMU_SAME_STATE);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    DISPATCH_ARRAYS(free_state, "fmi3FreeFMUState", FMU_ANY_STATE, 1, state, state);
    return AFTER(fmu_free_state(I, state), FMU_SAME_STATE);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    DISPATCH_ARRAYS(serialized_size, "fmi3SerializedFMUStateSize", FMU_ANY_STATE, 1, size, size);
    return AFTER(fmu_serialized_size(I, state, size), FMU_SAME_STATE);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    DISPATCH_ARRAYS(serialize, "fmi3SerializeFMUState", FMU_ANY_STATE, size, bytes, bytes);
    return AFTER(fmu_serialize(I, state, bytes, size), FMU_SAME_STATE);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    DISPATCH_ARRAYS(deserialize, "fmi3DeserializeFMUState", FMU_ANY_STATE, 1, state, size == 0 || bytes);
    return AFTER(fmu_deserialize(I, bytes, size, state), FMU_SAME_STATE);
}

/* --------------------------------------------------------------------------- co-simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(do_step, "fmi3DoStep", FMU_STEP);
    if (!fmu_step_starts(I, "fmi3DoStep", currentCommunicationPoint, communicationStepSize)) return fmi3Error;
    bool event = false, terminate = false, early = false;
    FmuStatus status = FMU_MODEL.do_step(instance, currentCommunicationPoint, communicationStepSize, &event,
                                         &terminate, &early);
    if (eventHandlingNeeded) *eventHandlingNeeded = event;
    if (terminateSimulation) *terminateSimulation = terminate;
    if (earlyReturn) *earlyReturn = early;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = status <= FMU_WARNING ? currentCommunicationPoint + communicationStepSize
                                                    : currentCommunicationPoint;
    if (status <= FMU_WARNING) I->time = currentCommunicationPoint + communicationStepSize;
    return (fmi3Status)fmu_after(I, status, FMU_SAME_STATE, true);
}

/* -------------------------------------------------------------------------- model exchange */

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    DISPATCH(enter_event_mode, "fmi3EnterEventMode", FMU_CONTINUOUS);
    return AFTER(FMU_MODEL.enter_event_mode(instance), FMU_STATE_EVENT);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    DISPATCH(update_discrete_states, "fmi3UpdateDiscreteStates", FMU_EVENT);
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
    return AFTER(status, FMU_SAME_STATE);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    DISPATCH(enter_continuous_time_mode, "fmi3EnterContinuousTimeMode", FMU_EVENT);
    return AFTER(FMU_MODEL.enter_continuous_time_mode(instance), FMU_STATE_CONTINUOUS);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(completed_integrator_step, "fmi3CompletedIntegratorStep", FMU_CONTINUOUS);
    bool event = false, terminate = false;
    FmuStatus status = FMU_MODEL.completed_integrator_step(instance, &event, &terminate);
    if (enterEventMode) *enterEventMode = event;
    if (terminateSimulation) *terminateSimulation = terminate;
    return AFTER(status, FMU_SAME_STATE);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    DISPATCH(set_time, "fmi3SetTime", FMU_EVENT | FMU_CONTINUOUS);
    FmuStatus status = FMU_MODEL.set_time(instance, time);
    if (status <= FMU_WARNING) I->time = time;
    return AFTER(status, FMU_SAME_STATE);
}

#define STATE_ARRAY(Name, function, qualifier, allowed)                                              \
    fmi3Status fmi3##Name(fmi3Instance instance, qualifier fmi3Float64 x[], size_t n) {              \
        DISPATCH_ARRAYS(function, "fmi3" #Name, allowed, n, x, x);                                   \
        return AFTER(FMU_MODEL.function(instance, x, n), FMU_SAME_STATE);                           \
    }
STATE_ARRAY(SetContinuousStates, set_continuous_states, const, FMU_CONTINUOUS)
STATE_ARRAY(GetContinuousStates, get_continuous_states, , ALLOWED_MODEL_EVALUATION)
STATE_ARRAY(GetContinuousStateDerivatives, get_derivatives, , ALLOWED_MODEL_EVALUATION)
STATE_ARRAY(GetEventIndicators, get_event_indicators, , ALLOWED_MODEL_EVALUATION)
STATE_ARRAY(GetNominalsOfContinuousStates, get_nominals, , ALLOWED_MODEL_EVALUATION)

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    DISPATCH_ARRAYS(number_of_continuous_states, "fmi3GetNumberOfContinuousStates", FMU_ANY_STATE, 1,
                    nContinuousStates, nContinuousStates);
    return (fmi3Status)FMU_MODEL.number_of_continuous_states(instance, nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    DISPATCH_ARRAYS(number_of_event_indicators, "fmi3GetNumberOfEventIndicators", FMU_ANY_STATE, 1,
                    nEventIndicators, nEventIndicators);
    return (fmi3Status)FMU_MODEL.number_of_event_indicators(instance, nEventIndicators);
}

/* ---------------------------------------------------------------- what no model provides */

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define FMI3_UNSUPPORTED(name, parameters) \
    fmi3Status fmi3##name parameters { return (fmi3Status)fmu_unsupported((const FmuHost *)instance, "fmi3" #name); }
#include "fmi_unsupported.h"
#pragma GCC diagnostic pop
