/* fmi2_functions.c: the FMI 2.0 functions (co-simulation and model exchange) of a model of the
 * version-neutral core (fmu_core.h): each turns the standard's types into the core's and calls
 * FMU_MODEL. A call is refused with an error naming it if the standard's state machine does not
 * allow it in the instance's state (the table below), or if the model lacks the function. */
#include <stdlib.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

const int FMU_FMI_VERSION = 2;

#define I ((FmuHost *)c)

/* The FMI 2.0 state machine: the states each function may be called in (co-simulation and model
 * exchange; a function of the other interface is refused as such). */
#define ALLOWED_GET \
    (FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_STEP | FMU_STEP_FAILED | FMU_TERMINATED | FMU_ERRORED)
#define ALLOWED_SET_REAL (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_STEP)
#define ALLOWED_SET_DISCRETE (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_EVENT | FMU_STEP)
#define ALLOWED_TERMINATE (FMU_EVENT | FMU_CONTINUOUS | FMU_STEP | FMU_STEP_FAILED)
#define ALLOWED_GET_STATE (FMU_ANY_STATE & ~FMU_ERRORED)
#define ALLOWED_STATUS (FMU_STEP | FMU_STEP_FAILED | FMU_TERMINATED)
#define ALLOWED_MODEL_EVALUATION (FMU_INITIALIZATION | FMU_EVENT | FMU_CONTINUOUS | FMU_TERMINATED | FMU_ERRORED)
#define ALLOWED_DERIVATIVES (FMU_EVENT | FMU_CONTINUOUS | FMU_TERMINATED | FMU_ERRORED)
#define ALLOWED_NOMINALS (FMU_INSTANTIATED | FMU_EVENT | FMU_CONTINUOUS | FMU_TERMINATED | FMU_ERRORED)

/* refuse the call without an instance, in a state that does not allow it, or if the model lacks the
 * function */
#define DISPATCH(function, name, allowed)                                                       \
    if (!c) return fmi2Error;                                                                   \
    if (!fmu_allowed(I, name, allowed)) return fmi2Error;                                       \
    if (!FMU_MODEL.function) return (fmi2Status)fmu_unsupported(I, name)

/* ... and an array argument that is NULL while values are asked for */
#define DISPATCH_ARRAYS(function, name, allowed, n, a, b)                                       \
    DISPATCH(function, name, allowed);                                                          \
    if ((n) > 0 && (!(a) || !(b))) return null_argument(c, name)

/* the model's status, the instance moved on to `next` (FMU_SAME_STATE: kept) */
#define AFTER(status, next) ((fmi2Status)fmu_after(I, (status), (next), false))

static fmi2Status null_argument(fmi2Component c, const char *function) {
    fmu_logf(I, FMU_ERROR, "%s: an array or pointer argument is NULL", function);
    return fmi2Error;
}

static void logger(const FmuHost *host, FmuStatus status, const char *category, const char *message) {
    ((fmi2CallbackLogger)host->logger)(host->environment, host->instance_name, (fmi2Status)status, category, "%s",
                                       message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    FmuHost host = {0};
    if (functions && functions->logger) {
        host.log = logger;
        host.logger = (void (*)(void))functions->logger;
        host.environment = functions->componentEnvironment;
    }
    host.instance_name = (char *)(instanceName ? instanceName : "");
    host.logging_on = loggingOn != fmi2False;
    host.interface = fmuType == fmi2ModelExchange ? FMU_MODEL_EXCHANGE : FMU_CO_SIMULATION;
    host.state = FMU_STATE_INSTANTIATED;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        fmu_logf(&host, FMU_ERROR, "fmi2Instantiate: unknown FMU type %d", (int)fmuType);
        return NULL;
    }
    char *resources = fmu_path_of_uri(fmuResourceLocation);
    void *instance = FMU_MODEL.instantiate(&host, host.interface, fmuGUID, resources, visible != fmi2False);
    free(resources);
    return instance;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c) FMU_MODEL.free_instance(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    DISPATCH(set_debug_logging, "fmi2SetDebugLogging", FMU_ANY_STATE);
    FmuStatus status = FMU_MODEL.set_debug_logging(c, loggingOn != fmi2False, categories ? n : 0, categories);
    return AFTER(status, FMU_SAME_STATE);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    DISPATCH(setup_experiment, "fmi2SetupExperiment", FMU_INSTANTIATED);
    FmuStatus status = FMU_MODEL.setup_experiment(c, toleranceDefined != fmi2False, tolerance, startTime,
                                                  stopTimeDefined != fmi2False, stopTime);
    if (status <= FMU_WARNING) I->time = startTime;
    return AFTER(status, FMU_SAME_STATE);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    DISPATCH(enter_initialization_mode, "fmi2EnterInitializationMode", FMU_INSTANTIATED);
    return AFTER(FMU_MODEL.enter_initialization_mode(c), FMU_STATE_INITIALIZATION);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    DISPATCH(exit_initialization_mode, "fmi2ExitInitializationMode", FMU_INITIALIZATION);
    return AFTER(FMU_MODEL.exit_initialization_mode(c),
                 I->interface == FMU_MODEL_EXCHANGE ? FMU_STATE_EVENT : FMU_STATE_STEP);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    DISPATCH(terminate, "fmi2Terminate", ALLOWED_TERMINATE);
    return AFTER(FMU_MODEL.terminate(c), FMU_STATE_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) {
    DISPATCH(reset, "fmi2Reset", FMU_ANY_STATE);
    FmuStatus status = FMU_MODEL.reset(c);
    if (status <= FMU_WARNING) I->time = 0.0;
    return AFTER(status, FMU_STATE_INSTANTIATED);
}

/* ------------------------------------------------------------------------------ variables */

#define ACCESSORS(Name, ctype, get, set, settable)                                                                  \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) {           \
        DISPATCH_ARRAYS(get, "fmi2Get" #Name, ALLOWED_GET, nvr, vr, value);                                         \
        return AFTER(FMU_MODEL.get(c, vr, nvr, value), FMU_SAME_STATE);                                             \
    }                                                                                                               \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const ctype value[]) {     \
        DISPATCH_ARRAYS(set, "fmi2Set" #Name, settable, nvr, vr, value);                                            \
        return AFTER(FMU_MODEL.set(c, vr, nvr, value), FMU_SAME_STATE);                                             \
    }
ACCESSORS(Real, fmi2Real, get_float64, set_float64, ALLOWED_SET_REAL)
ACCESSORS(Integer, fmi2Integer, get_int32, set_int32, ALLOWED_SET_DISCRETE)
ACCESSORS(String, fmi2String, get_string, set_string, ALLOWED_SET_DISCRETE)

/* fmi2Boolean is an int, the core's Boolean a bool: converted through a buffer */
enum { SMALL = 64 };

static fmi2Status out_of_memory(fmi2Component c, const char *function) {
    fmu_logf(I, FMU_ERROR, "%s: out of memory", function);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    DISPATCH_ARRAYS(get_boolean, "fmi2GetBoolean", ALLOWED_GET, nvr, vr, value);
    bool small[SMALL], *b = nvr <= SMALL ? small : malloc(nvr * sizeof *b);
    if (!b) return out_of_memory(c, "fmi2GetBoolean");
    FmuStatus status = FMU_MODEL.get_boolean(c, vr, nvr, b);
    if (status <= FMU_WARNING)
        for (size_t i = 0; i < nvr; i++) value[i] = b[i] ? fmi2True : fmi2False;
    if (b != small) free(b);
    return AFTER(status, FMU_SAME_STATE);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    DISPATCH_ARRAYS(set_boolean, "fmi2SetBoolean", ALLOWED_SET_DISCRETE, nvr, vr, value);
    bool small[SMALL] = {false}, *b = nvr <= SMALL ? small : malloc(nvr * sizeof *b);
    if (!b) return out_of_memory(c, "fmi2SetBoolean");
    for (size_t i = 0; i < nvr; i++) b[i] = value[i] != fmi2False;
    FmuStatus status = FMU_MODEL.set_boolean(c, vr, nvr, b);
    if (b != small) free(b);
    return AFTER(status, FMU_SAME_STATE);
}

/* ------------------------------------------------------------------------------ FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(get_state, "fmi2GetFMUstate", ALLOWED_GET_STATE, 1, state, state);
    return AFTER(fmu_get_state(I, state), FMU_SAME_STATE);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    DISPATCH(set_state, "fmi2SetFMUstate", FMU_ANY_STATE);
    return AFTER(fmu_set_state(I, state), FMU_SAME_STATE);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(free_state, "fmi2FreeFMUstate", FMU_ANY_STATE, 1, state, state);
    return AFTER(fmu_free_state(I, state), FMU_SAME_STATE);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    DISPATCH_ARRAYS(serialized_size, "fmi2SerializedFMUstateSize", FMU_ANY_STATE, 1, size, size);
    return AFTER(fmu_serialized_size(I, state, size), FMU_SAME_STATE);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    DISPATCH_ARRAYS(serialize, "fmi2SerializeFMUstate", FMU_ANY_STATE, size, bytes, bytes);
    return AFTER(fmu_serialize(I, state, (unsigned char *)bytes, size), FMU_SAME_STATE);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(deserialize, "fmi2DeSerializeFMUstate", FMU_ANY_STATE, 1, state, size == 0 || bytes);
    return AFTER(fmu_deserialize(I, (const unsigned char *)bytes, size, state), FMU_SAME_STATE);
}

/* --------------------------------------------------------------------------- co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(do_step, "fmi2DoStep", FMU_STEP);
    if (!fmu_step_starts(I, "fmi2DoStep", currentCommunicationPoint, communicationStepSize)) return fmi2Error;
    FmuStatus status = FMU_MODEL.do_step(c, currentCommunicationPoint, communicationStepSize, NULL, NULL, NULL);
    if (status <= FMU_WARNING) I->time = currentCommunicationPoint + communicationStepSize;
    return (fmi2Status)fmu_after(I, status, FMU_SAME_STATE, true);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    if (!c) return fmi2Error;
    if (!fmu_allowed(I, "fmi2SetRealInputDerivatives", FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_STEP))
        return fmi2Error;
    if (nvr == 0) return fmi2OK;
    fmu_logf(I, FMU_ERROR, "fmi2SetRealInputDerivatives: the inputs are held constant over a step "
             "(canInterpolateInputs=\"false\")");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    if (!c) return fmi2Error;
    if (!fmu_allowed(I, "fmi2GetRealOutputDerivatives", FMU_STEP | FMU_STEP_FAILED | FMU_TERMINATED | FMU_ERRORED))
        return fmi2Error;
    if (nvr == 0) return fmi2OK;
    fmu_logf(I, FMU_ERROR, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
    return fmi2Error;
}

/* a step never returns fmi2Pending: there is no asynchronous status to tell */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    if (!c || !fmu_allowed(I, "fmi2GetStatus", ALLOWED_STATUS)) return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (!c || !value || !fmu_allowed(I, "fmi2GetRealStatus", ALLOWED_STATUS)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = I->time; /* the end of the last successful step */
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    if (!c || !fmu_allowed(I, "fmi2GetIntegerStatus", ALLOWED_STATUS)) return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!c || !value || !fmu_allowed(I, "fmi2GetBooleanStatus", ALLOWED_STATUS)) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    if (!c || !fmu_allowed(I, "fmi2GetStringStatus", ALLOWED_STATUS)) return fmi2Error;
    return fmi2Discard;
}

/* -------------------------------------------------------------------------- model exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    DISPATCH(enter_event_mode, "fmi2EnterEventMode", FMU_EVENT | FMU_CONTINUOUS);
    return AFTER(FMU_MODEL.enter_event_mode(c), FMU_STATE_EVENT);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    DISPATCH_ARRAYS(update_discrete_states, "fmi2NewDiscreteStates", FMU_EVENT, 1, info, info);
    bool again = false, terminate = false, nominals = false, values = false, defined = false;
    double next = 0.0;
    FmuStatus status = FMU_MODEL.update_discrete_states(c, &again, &terminate, &nominals, &values, &defined, &next);
    info->newDiscreteStatesNeeded = again;
    info->terminateSimulation = terminate;
    info->nominalsOfContinuousStatesChanged = nominals;
    info->valuesOfContinuousStatesChanged = values;
    info->nextEventTimeDefined = defined;
    info->nextEventTime = next;
    return AFTER(status, FMU_SAME_STATE);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    DISPATCH(enter_continuous_time_mode, "fmi2EnterContinuousTimeMode", FMU_EVENT);
    return AFTER(FMU_MODEL.enter_continuous_time_mode(c), FMU_STATE_CONTINUOUS);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH_ARRAYS(completed_integrator_step, "fmi2CompletedIntegratorStep", FMU_CONTINUOUS, 1, enterEventMode,
                    terminateSimulation);
    bool event = false, terminate = false;
    FmuStatus status = FMU_MODEL.completed_integrator_step(c, &event, &terminate);
    *enterEventMode = event;
    *terminateSimulation = terminate;
    return AFTER(status, FMU_SAME_STATE);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    DISPATCH(set_time, "fmi2SetTime", FMU_EVENT | FMU_CONTINUOUS);
    FmuStatus status = FMU_MODEL.set_time(c, time);
    if (status <= FMU_WARNING) I->time = time;
    return AFTER(status, FMU_SAME_STATE);
}

#define STATE_ARRAY(Name, function, qualifier, allowed)                                              \
    fmi2Status fmi2##Name(fmi2Component c, qualifier fmi2Real x[], size_t nx) {                    \
        DISPATCH_ARRAYS(function, "fmi2" #Name, allowed, nx, x, x);                                  \
        return AFTER(FMU_MODEL.function(c, x, nx), FMU_SAME_STATE);                                  \
    }
STATE_ARRAY(SetContinuousStates, set_continuous_states, const, FMU_CONTINUOUS)
STATE_ARRAY(GetContinuousStates, get_continuous_states, , ALLOWED_MODEL_EVALUATION)
STATE_ARRAY(GetDerivatives, get_derivatives, , ALLOWED_DERIVATIVES)
STATE_ARRAY(GetEventIndicators, get_event_indicators, , ALLOWED_MODEL_EVALUATION)
STATE_ARRAY(GetNominalsOfContinuousStates, get_nominals, , ALLOWED_NOMINALS)

/* ---------------------------------------------------------------- what no model provides */

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define FMI2_UNSUPPORTED(name, parameters) \
    fmi2Status fmi2##name parameters { return (fmi2Status)fmu_unsupported((const FmuHost *)instance, "fmi2" #name); }
#include "fmi_unsupported.h"
#pragma GCC diagnostic pop
