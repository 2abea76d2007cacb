/* fmi2_functions.c: the FMI 2.0 functions (co-simulation and model exchange) of a model of the
 * version-neutral core (fmu_core.h): each turns the standard's types into the core's and calls
 * FMU_MODEL. A function the model lacks is refused with an error naming it. */
#include <stdlib.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

const int FMU_FMI_VERSION = 2;

#define I ((const FmuHost *)c)

/* refuse the call without an instance, or if the model lacks the function */
#define DISPATCH(function, name)                                                                \
    if (!c) return fmi2Error;                                                                   \
    if (!FMU_MODEL.function) return (fmi2Status)fmu_unsupported(I, name)

/* ... and an array argument that is NULL while values are asked for */
#define DISPATCH_ARRAYS(function, name, n, a, b)                                                \
    DISPATCH(function, name);                                                                   \
    if ((n) > 0 && (!(a) || !(b))) return null_argument(c, name)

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
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        fmu_logf(&host, FMU_ERROR, "fmi2Instantiate: unknown FMU type %d", (int)fmuType);
        return NULL;
    }
    char *resources = fmu_path_of_uri(fmuResourceLocation);
    void *instance = FMU_MODEL.instantiate(&host, fmuType == fmi2ModelExchange ? FMU_MODEL_EXCHANGE : FMU_CO_SIMULATION,
                                           fmuGUID, resources, visible != fmi2False);
    free(resources);
    return instance;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c) FMU_MODEL.free_instance(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    DISPATCH(set_debug_logging, "fmi2SetDebugLogging");
    return (fmi2Status)FMU_MODEL.set_debug_logging(c, loggingOn != fmi2False, categories ? n : 0, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    DISPATCH(setup_experiment, "fmi2SetupExperiment");
    return (fmi2Status)FMU_MODEL.setup_experiment(c, toleranceDefined != fmi2False, tolerance, startTime,
                                                   stopTimeDefined != fmi2False, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    DISPATCH(enter_initialization_mode, "fmi2EnterInitializationMode");
    return (fmi2Status)FMU_MODEL.enter_initialization_mode(c);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    DISPATCH(exit_initialization_mode, "fmi2ExitInitializationMode");
    return (fmi2Status)FMU_MODEL.exit_initialization_mode(c);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    DISPATCH(terminate, "fmi2Terminate");
    return (fmi2Status)FMU_MODEL.terminate(c);
}

fmi2Status fmi2Reset(fmi2Component c) {
    DISPATCH(reset, "fmi2Reset");
    return (fmi2Status)FMU_MODEL.reset(c);
}

/* ------------------------------------------------------------------------------ variables */

#define ACCESSORS(Name, ctype, get, set)                                                                            \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) {           \
        DISPATCH_ARRAYS(get, "fmi2Get" #Name, nvr, vr, value);                                                      \
        return (fmi2Status)FMU_MODEL.get(c, vr, nvr, value);                                                        \
    }                                                                                                               \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const ctype value[]) {     \
        DISPATCH_ARRAYS(set, "fmi2Set" #Name, nvr, vr, value);                                                      \
        return (fmi2Status)FMU_MODEL.set(c, vr, nvr, value);                                                        \
    }
ACCESSORS(Real, fmi2Real, get_float64, set_float64)
ACCESSORS(Integer, fmi2Integer, get_int32, set_int32)
ACCESSORS(String, fmi2String, get_string, set_string)

/* fmi2Boolean is an int, the core's Boolean a bool: converted through a buffer */
enum { SMALL = 64 };

static fmi2Status out_of_memory(fmi2Component c, const char *function) {
    fmu_logf(I, FMU_ERROR, "%s: out of memory", function);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    DISPATCH_ARRAYS(get_boolean, "fmi2GetBoolean", nvr, vr, value);
    bool small[SMALL], *b = nvr <= SMALL ? small : malloc(nvr * sizeof *b);
    if (!b) return out_of_memory(c, "fmi2GetBoolean");
    FmuStatus status = FMU_MODEL.get_boolean(c, vr, nvr, b);
    if (status <= FMU_WARNING)
        for (size_t i = 0; i < nvr; i++) value[i] = b[i] ? fmi2True : fmi2False;
    if (b != small) free(b);
    return (fmi2Status)status;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    DISPATCH_ARRAYS(set_boolean, "fmi2SetBoolean", nvr, vr, value);
    bool small[SMALL] = {false}, *b = nvr <= SMALL ? small : malloc(nvr * sizeof *b);
    if (!b) return out_of_memory(c, "fmi2SetBoolean");
    for (size_t i = 0; i < nvr; i++) b[i] = value[i] != fmi2False;
    FmuStatus status = FMU_MODEL.set_boolean(c, vr, nvr, b);
    if (b != small) free(b);
    return (fmi2Status)status;
}

/* ------------------------------------------------------------------------------ FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(get_state, "fmi2GetFMUstate", 1, state, state);
    return (fmi2Status)FMU_MODEL.get_state(c, state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    DISPATCH(set_state, "fmi2SetFMUstate");
    return (fmi2Status)FMU_MODEL.set_state(c, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(free_state, "fmi2FreeFMUstate", 1, state, state);
    return (fmi2Status)FMU_MODEL.free_state(c, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    DISPATCH_ARRAYS(serialized_size, "fmi2SerializedFMUstateSize", 1, size, size);
    return (fmi2Status)FMU_MODEL.serialized_size(c, state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    DISPATCH_ARRAYS(serialize, "fmi2SerializeFMUstate", size, bytes, bytes);
    return (fmi2Status)FMU_MODEL.serialize(c, state, (unsigned char *)bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    DISPATCH_ARRAYS(deserialize, "fmi2DeSerializeFMUstate", 1, state, size == 0 || bytes);
    return (fmi2Status)FMU_MODEL.deserialize(c, (const unsigned char *)bytes, size, state);
}

/* --------------------------------------------------------------------------- co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH(do_step, "fmi2DoStep");
    return (fmi2Status)FMU_MODEL.do_step(c, currentCommunicationPoint, communicationStepSize, NULL, NULL, NULL);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    fmu_logf(I, FMU_ERROR, "fmi2SetRealInputDerivatives: the inputs are held constant over a step "
             "(canInterpolateInputs=\"false\")");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    fmu_logf(I, FMU_ERROR, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
    return fmi2Error;
}

/* a step never returns fmi2Pending: there is no asynchronous status to tell */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return c ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (!c || !value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime || !FMU_MODEL.last_successful_time) return fmi2Discard;
    return (fmi2Status)FMU_MODEL.last_successful_time(c, value);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return c ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!c || !value) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return c ? fmi2Discard : fmi2Error;
}

/* -------------------------------------------------------------------------- model exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    DISPATCH(enter_event_mode, "fmi2EnterEventMode");
    return (fmi2Status)FMU_MODEL.enter_event_mode(c);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    DISPATCH_ARRAYS(update_discrete_states, "fmi2NewDiscreteStates", 1, info, info);
    bool again = false, terminate = false, nominals = false, values = false, defined = false;
    double next = 0.0;
    FmuStatus status = FMU_MODEL.update_discrete_states(c, &again, &terminate, &nominals, &values, &defined, &next);
    info->newDiscreteStatesNeeded = again;
    info->terminateSimulation = terminate;
    info->nominalsOfContinuousStatesChanged = nominals;
    info->valuesOfContinuousStatesChanged = values;
    info->nextEventTimeDefined = defined;
    info->nextEventTime = next;
    return (fmi2Status)status;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    DISPATCH(enter_continuous_time_mode, "fmi2EnterContinuousTimeMode");
    return (fmi2Status)FMU_MODEL.enter_continuous_time_mode(c);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    DISPATCH_ARRAYS(completed_integrator_step, "fmi2CompletedIntegratorStep", 1, enterEventMode,
                    terminateSimulation);
    bool event = false, terminate = false;
    FmuStatus status = FMU_MODEL.completed_integrator_step(c, &event, &terminate);
    *enterEventMode = event;
    *terminateSimulation = terminate;
    return (fmi2Status)status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    DISPATCH(set_time, "fmi2SetTime");
    return (fmi2Status)FMU_MODEL.set_time(c, time);
}

#define STATE_ARRAY(Name, function, qualifier)                                                       \
    fmi2Status fmi2##Name(fmi2Component c, qualifier fmi2Real x[], size_t nx) {                    \
        DISPATCH_ARRAYS(function, "fmi2" #Name, nx, x, x);                                           \
        return (fmi2Status)FMU_MODEL.function(c, x, nx);                                             \
    }
STATE_ARRAY(SetContinuousStates, set_continuous_states, const)
STATE_ARRAY(GetContinuousStates, get_continuous_states, )
STATE_ARRAY(GetDerivatives, get_derivatives, )
STATE_ARRAY(GetEventIndicators, get_event_indicators, )
STATE_ARRAY(GetNominalsOfContinuousStates, get_nominals, )

/* ---------------------------------------------------------------- what no model provides */

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define FMI2_UNSUPPORTED(name, parameters) \
    fmi2Status fmi2##name parameters { return (fmi2Status)fmu_unsupported((const FmuHost *)instance, "fmi2" #name); }
#include "fmi_unsupported.h"
#pragma GCC diagnostic pop
