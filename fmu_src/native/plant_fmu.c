/*
 * plant_fmu.c: the FMU side of the native plant: the model of the version-neutral core
 * (fmu_core.h) over the mathematics of auv_plant.c. With fmi2_functions.c or fmi3_functions.c it
 * is AUVPlantC, which offers co-simulation and model exchange: the same variables, parameters
 * and checks as the pythonfmu plant AUVPlant (docs/model.md, docs/cosimulation.md); the value
 * references come from the generated header auv_plant_variables.h (written by
 * cosim/build/native_plant.py from the Python tables). The core keeps the FMI state machine: a
 * function here is only called in a state the standard allows it in.
 *
 * Co-simulation, a step from t to t + h: tau is held constant over the step (zero-order hold),
 * the ocean current is v_c(t) + v_c_dot(t) (s - t) (first-order hold from the inputs at t), and
 * the state is advanced by n = max(1, ceil(h / max_substep * (1 - 1e-9))) equal classical RK4
 * substeps of h / n. The outputs at t_k are the state at t_k and the velocity through the water
 * nu_r in the current the plant integrated with, at t_k (no direct feedthrough; at the start, in
 * the current inputs of initialization).
 *
 * Model exchange: the continuous states are x = [eta, nu] (outputs), their derivatives the
 * variables der(eta.x) ... der(nu.r), computed from the states and the inputs last set (the
 * current as it is now); nu_r is that of the states in the current input. There are no events
 * and no event indicators.
 *
 * Errors (an error status, with a message through the host's logger naming the variable):
 * invalid parameters at ExitInitializationMode (the rules of auv_model.parameters), non-finite
 * inputs, a step that needs more substeps than max_substeps, a non-finite state (naming the
 * inputs that drove it there) and the theta = +-90 deg singularity in a step or a derivative. A
 * failed step leaves the state and the outputs at their last valid values.
 */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "auv_plant.h"
#include "auv_plant_rules.h"
#include "auv_plant_variables.h"
#include "fmu_core.h"

#define STATE_MAGIC 0x43565541u /* "AUVC" */
#define STATE_VERSION 3u
#define DEGREES (180.0 / 3.14159265358979323846)

/* Everything of the model that makes up the FMU state (the core keeps its state and time beside
 * it): copied by GetFMUState, serialized as bytes. */
typedef struct {
    double time;
    double real[AUV_N_REAL];    /* every Real variable by value reference; the state outputs hold x */
    double current[3];          /* co-simulation: the current (NED) the plant integrated with, at `time` */
    int boolean[AUV_N_BOOLEAN]; /* every Boolean variable, by value reference - AUV_VR_BOOLEAN */
    PlantModel model;           /* built at ExitInitializationMode */
} PlantState;

typedef struct {
    FmuHost host; /* first: the per-standard files log through it */
    int log_events;
    PlantState s;
} Plant;

typedef struct {
    unsigned int magic;
    unsigned int version;
    unsigned long long size;
} StateHeader;

/* "fmi2<name>" or "fmi3<name>" (a string literal) */
#define fmi(name) (FMU_FMI_VERSION == 2 ? "fmi2" name : "fmi3" name)

/* Errors are always reported; other messages only with logging switched on. */
__attribute__((format(printf, 3, 4)))
static void log_message(const Plant *plant, FmuStatus status, const char *format, ...) {
    if (status == FMU_OK && !(plant->host.logging_on && plant->log_events)) return;
    if (status == FMU_WARNING && !plant->host.logging_on) return;
    va_list args;
    va_start(args, format);
    fmu_vlogf(&plant->host, status, format, args);
    va_end(args);
}

#define LOG_ERROR(plant, ...) log_message((plant), FMU_ERROR, __VA_ARGS__)

/* Log an error and return FMU_ERROR (the core then puts the instance into the error state). */
__attribute__((format(printf, 2, 3)))
static FmuStatus fail(Plant *plant, const char *format, ...) {
    va_list args;
    va_start(args, format);
    fmu_vlogf(&plant->host, FMU_ERROR, format, args);
    va_end(args);
    return FMU_ERROR;
}

static int in_block(unsigned int r, unsigned int first, unsigned int count) { return r >= first && r - first < count; }

/* the independent variable time (FMI 3.0 only) */
static int is_time(unsigned int r) { return AUV_VR_TIME >= 0 && r == (unsigned int)(AUV_VR_TIME + 0); }

static int is_pre_initialization(const Plant *plant) {
    return plant->host.state == FMU_STATE_INSTANTIATED || plant->host.state == FMU_STATE_INITIALIZATION;
}

static int is_model_exchange(const Plant *plant) { return plant->host.interface == FMU_MODEL_EXCHANGE; }

static void set_defaults(PlantState *s) {
    memset(s, 0, sizeof *s);
    memcpy(s->real, AUV_REAL_START, sizeof s->real);
    memcpy(s->boolean, AUV_BOOLEAN_START, sizeof s->boolean);
}

/* the inputs `first` ... `first + n - 1` checked to be finite; 0 after logging the first that is not */
static int finite_inputs(const Plant *plant, unsigned int first, int n, const char *when) {
    char a[40];
    for (int j = 0; j < n; j++) {
        const double value = plant->s.real[first + j];
        if (!isfinite(value)) {
            fmu_format_double(a, sizeof a, value);
            LOG_ERROR(plant, "input %s is not finite %s: got %s", AUV_REAL_NAMES[first + j], when, a);
            return 0;
        }
    }
    return 1;
}

/* the inputs as set, checked to be finite; 0 after logging which is not */
static int inputs(Plant *plant, PlantInputs *in, const char *when) {
    if (!finite_inputs(plant, AUV_VR_INPUT, AUV_N_INPUT, when)) return 0;
    memcpy(in->tau, &plant->s.real[AUV_VR_TAU], sizeof in->tau);
    memcpy(in->v_c, &plant->s.real[AUV_VR_V_C], sizeof in->v_c);
    memcpy(in->a_c, &plant->s.real[AUV_VR_V_C_DOT], sizeof in->a_c);
    in->still = plant_still(in->v_c, in->a_c);
    return 1;
}

/* nu_r of the co-simulation plant's state in the current it integrated with */
static void publish(PlantState *s) {
    plant_relative_velocity(&s->real[AUV_VR_STATE], s->current, &s->real[AUV_VR_NU_R]);
}

/* ------------------------------------------------------------------------------------------ */
/* Instances                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void *instantiate(const FmuHost *host, FmuInterface interface, const char *token, const char *resources,
                         bool visible) {
    (void)resources, (void)visible;
    const char *function = FMU_FMI_VERSION == 2 ? "fmi2Instantiate"
                           : interface == FMU_MODEL_EXCHANGE ? "fmi3InstantiateModelExchange"
                                                             : "fmi3InstantiateCoSimulation";
    if (!host->instance_name[0]) {
        fmu_logf(host, FMU_ERROR, "%s: the instance name must not be empty", function);
        return NULL;
    }
    if (token == NULL || strcmp(token, AUV_GUID) != 0) {
        fmu_logf(host, FMU_ERROR, "%s: wrong %s (the modelDescription.xml does not belong to this binary)", function,
                 FMU_FMI_VERSION == 2 ? "GUID" : "instantiation token");
        return NULL;
    }
    Plant *plant = calloc(1, sizeof *plant);
    if (plant == NULL) return NULL;
    if (!fmu_host_copy(&plant->host, host)) {
        free(plant);
        return NULL;
    }
    plant->log_events = 1;
    set_defaults(&plant->s);
    log_message(plant, FMU_OK, "%s: %s", function, plant->host.instance_name);
    return plant;
}

static void free_instance(void *instance) {
    Plant *plant = instance;
    fmu_host_free(&plant->host);
    free(plant);
}

static FmuStatus set_debug_logging(void *instance, bool on, size_t n, const char *const categories[]) {
    Plant *plant = instance;
    plant->host.logging_on = on;
    plant->log_events = n == 0;
    for (size_t i = 0; i < n; i++) {
        const char *category = categories[i];
        if (category == NULL) continue;
        if (strcmp(category, "logEvents") == 0 || strcmp(category, "logAll") == 0) {
            plant->log_events = 1;
        } else if (strcmp(category, "logStatusError") != 0 && strcmp(category, "logStatusWarning") != 0) {
            LOG_ERROR(plant, "unknown log category \"%s\"; valid categories: logEvents, logStatusWarning, "
                      "logStatusError, logAll", category);
            return FMU_ERROR;
        }
    }
    return FMU_OK;
}

static FmuStatus setup_experiment(void *instance, bool tolerance_defined, double tolerance, double start,
                                  bool stop_defined, double stop) {
    Plant *plant = instance;
    char a[40];
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    const char *function = FMU_FMI_VERSION == 2 ? "fmi2SetupExperiment" : "fmi3EnterInitializationMode";
    if (!isfinite(start)) {
        fmu_format_double(a, sizeof a, start);
        LOG_ERROR(plant, "%s: the start time must be finite, got %s", function, a);
        return FMU_ERROR;
    }
    plant->s.time = start;
    return FMU_OK;
}

static void report_problem(void *context, const char *text) { LOG_ERROR((const Plant *)context, "%s", text); }

/* the model of the parameters as set; 0 after logging why not */
static int build_model(const Plant *plant, PlantModel *model, const char *function, int *problems) {
    *problems = plant_check_parameters(plant->s.real, plant->s.boolean, report_problem, (void *)plant);
    if (*problems > 0) {
        LOG_ERROR(plant, "%s: %d invalid parameter%s (see the messages above)", function, *problems,
                  *problems == 1 ? "" : "s");
        return 0;
    }
    if (!plant_build(model, &plant->s.real[AUV_VR_VEHICLE], plant->s.boolean[AUV_VR_FIVE_DOF - AUV_VR_BOOLEAN])) {
        LOG_ERROR(plant, "%s: the mass matrix M is singular", function);
        return 0;
    }
    return 1;
}

static FmuStatus exit_initialization_mode(void *instance) {
    Plant *plant = instance;
    PlantState *s = &plant->s;
    int problems;
    const char *function = fmi("ExitInitializationMode");
    if (!build_model(plant, &s->model, function, &problems)) return FMU_ERROR;
    char a[40], when[80];
    fmu_format_double(a, sizeof a, s->time);
    snprintf(when, sizeof when, "at t = %s s", a);
    if (!finite_inputs(plant, AUV_VR_V_C, 3, when)) return FMU_ERROR;
    /* x(t0) = [eta0, nu0], in the current of the inputs of initialization */
    memcpy(&s->real[AUV_VR_STATE], &s->real[AUV_VR_STATE0], AUV_N_STATE * sizeof(double));
    memcpy(s->current, &s->real[AUV_VR_V_C], sizeof s->current);
    publish(s);
    return FMU_OK;
}

static FmuStatus reset(void *instance) {
    set_defaults(&((Plant *)instance)->s);
    return FMU_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Variables                                                                                   */
/* ------------------------------------------------------------------------------------------ */

/* x_dot at the state and inputs as set (model exchange); the model is built on demand in
 * initialization mode. FMU_ERROR after logging why not. */
static FmuStatus derivatives(Plant *plant, double x_dot[N_X], const char *function) {
    PlantModel built;
    const PlantModel *model = &plant->s.model;
    const double *x = &plant->s.real[is_pre_initialization(plant) ? AUV_VR_STATE0 : AUV_VR_STATE];
    PlantInputs in;
    char when[120], a[40], b[40];
    int problems;
    fmu_format_double(a, sizeof a, plant->s.time);
    snprintf(when, sizeof when, "at t = %s s", a);
    if (is_pre_initialization(plant)) {
        if (!build_model(plant, &built, function, &problems)) return FMU_ERROR;
        model = &built;
    }
    if (!inputs(plant, &in, when)) return FMU_ERROR;
    if (plant_derivative(model, x, &in, 0.0, x_dot) != PLANT_OK) {
        fmu_format_double(b, sizeof b, x[X_THETA] * DEGREES);
        LOG_ERROR(plant, "%s: pitch angle theta = %s deg %s is at the +-90 deg singularity of the zyx Euler-angle "
                  "kinematics (T_Theta is undefined there)", function, b, when);
        return FMU_ERROR;
    }
    for (int j = 0; j < N_X; j++) {
        if (!isfinite(x_dot[j])) {
            LOG_ERROR(plant, "%s: the derivative of %s is not finite %s (the state or an input left any physical "
                      "range)", function, AUV_REAL_NAMES[AUV_VR_STATE + j], when);
            return FMU_ERROR;
        }
    }
    return FMU_OK;
}

static FmuStatus get_float64(void *instance, const unsigned int vr[], size_t n, double values[]) {
    Plant *plant = instance;
    const char *function = FMU_FMI_VERSION == 2 ? "fmi2GetReal" : "fmi3GetFloat64";
    const int instantiated = plant->host.state == FMU_STATE_INSTANTIATED;
    double x_dot[N_X];
    int have_derivatives = 0;
    for (size_t i = 0; i < n; i++) {
        const unsigned int r = vr[i];
        if (is_time(r)) {
            values[i] = plant->s.time;
        } else if (r >= AUV_N_REAL) {
            LOG_ERROR(plant, "%s: unknown value reference %u", function, r);
            return FMU_ERROR;
        } else if (r < AUV_VR_INPUT && instantiated) { /* FMI 3.0: gets are allowed, outputs have no value yet */
            LOG_ERROR(plant, "%s: %s has no value before initialization mode (it is computed from then on)", function,
                      AUV_REAL_NAMES[r]);
            return FMU_ERROR;
        } else if (in_block(r, AUV_VR_STATE, AUV_N_STATE) && is_pre_initialization(plant)) {
            /* in initialization mode the outputs show the initial state [eta0, nu0] */
            values[i] = plant->s.real[AUV_VR_STATE0 + (r - AUV_VR_STATE)];
        } else if (in_block(r, AUV_VR_NU_R, AUV_N_NU_R) && (is_pre_initialization(plant) || is_model_exchange(plant))) {
            /* in initialization mode, and in model exchange: the state in the current input now */
            double nu_r[3];
            plant_relative_velocity(&plant->s.real[is_pre_initialization(plant) ? AUV_VR_STATE0 : AUV_VR_STATE],
                                    &plant->s.real[AUV_VR_V_C], nu_r);
            values[i] = nu_r[r - AUV_VR_NU_R];
        } else if (in_block(r, AUV_VR_DERIVATIVE, AUV_N_DERIVATIVE)) {
            if (!have_derivatives && derivatives(plant, x_dot, function) != FMU_OK) return FMU_ERROR;
            have_derivatives = 1;
            values[i] = x_dot[r - AUV_VR_DERIVATIVE];
        } else {
            values[i] = plant->s.real[r];
        }
    }
    return FMU_OK;
}

static FmuStatus set_float64(void *instance, const unsigned int vr[], size_t n, const double values[]) {
    Plant *plant = instance;
    const char *function = (FMU_FMI_VERSION == 2 ? "fmi2SetReal" : "fmi3SetFloat64");
    for (size_t i = 0; i < n; i++) {
        const unsigned int r = vr[i];
        if (r >= AUV_N_REAL) {
            LOG_ERROR(plant, "%s: unknown value reference %u", function, r);
            return FMU_ERROR;
        }
        if (r < AUV_VR_INPUT) {
            LOG_ERROR(plant, "%s: %s is %s and cannot be set", function, AUV_REAL_NAMES[r],
                      in_block(r, AUV_VR_DERIVATIVE, AUV_N_DERIVATIVE) ? "a state derivative" : "an output");
            return FMU_ERROR;
        }
        if (r >= AUV_VR_PARAMETER && !is_pre_initialization(plant)) {
            LOG_ERROR(plant, "%s: parameter %s has variability \"fixed\" and cannot be changed after initialization",
                      function, AUV_REAL_NAMES[r]);
            return FMU_ERROR;
        }
        plant->s.real[r] = values[i];
    }
    return FMU_OK;
}

static FmuStatus get_boolean(void *instance, const unsigned int vr[], size_t n, bool values[]) {
    Plant *plant = instance;
    for (size_t i = 0; i < n; i++) {
        if (!in_block(vr[i], AUV_VR_BOOLEAN, AUV_N_BOOLEAN)) {
            LOG_ERROR(plant, "%s: unknown value reference %u", fmi("GetBoolean"), vr[i]);
            return FMU_ERROR;
        }
        values[i] = plant->s.boolean[vr[i] - AUV_VR_BOOLEAN] != 0;
    }
    return FMU_OK;
}

static FmuStatus set_boolean(void *instance, const unsigned int vr[], size_t n, const bool values[]) {
    Plant *plant = instance;
    const char *function = fmi("SetBoolean");
    for (size_t i = 0; i < n; i++) {
        if (!in_block(vr[i], AUV_VR_BOOLEAN, AUV_N_BOOLEAN)) {
            LOG_ERROR(plant, "%s: unknown value reference %u", function, vr[i]);
            return FMU_ERROR;
        }
        if (!is_pre_initialization(plant)) {
            LOG_ERROR(plant, "%s: parameter %s has variability \"fixed\" and cannot be changed after initialization",
                      function, AUV_BOOLEAN_NAMES[vr[i] - AUV_VR_BOOLEAN]);
            return FMU_ERROR;
        }
        plant->s.boolean[vr[i] - AUV_VR_BOOLEAN] = values[i] ? 1 : 0;
    }
    return FMU_OK;
}

/* There are no variables of the other types. */
static FmuStatus no_variables(void *instance, const char *function, size_t n, const unsigned int vr[]) {
    if (n == 0) return FMU_OK;
    LOG_ERROR((Plant *)instance, "%s: unknown value reference %u (this FMU has no variables of that type)", function,
              vr[0]);
    return FMU_ERROR;
}

#define NO_VARIABLES(kind, ctype, get2, get3, set2, set3)                                                          \
    static FmuStatus get_##kind(void *instance, const unsigned int vr[], size_t n, ctype values[]) {               \
        (void)values;                                                                                              \
        return no_variables(instance, FMU_FMI_VERSION == 2 ? "fmi2" get2 : "fmi3" get3, n, vr);                    \
    }                                                                                                              \
    static FmuStatus set_##kind(void *instance, const unsigned int vr[], size_t n, const ctype values[]) {         \
        (void)values;                                                                                              \
        return no_variables(instance, FMU_FMI_VERSION == 2 ? "fmi2" set2 : "fmi3" set3, n, vr);                    \
    }
typedef const char *text;
NO_VARIABLES(int32, int32_t, "GetInteger", "GetInt32", "SetInteger", "SetInt32")
NO_VARIABLES(int64, int64_t, "GetInt64", "GetInt64", "SetInt64", "SetInt64")
NO_VARIABLES(uint64, uint64_t, "GetUInt64", "GetUInt64", "SetUInt64", "SetUInt64")
NO_VARIABLES(string, text, "GetString", "GetString", "SetString", "SetString")

/* ------------------------------------------------------------------------------------------ */
/* FMU state                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static FmuStatus get_state(void *instance, void **state) {
    Plant *plant = instance;
    PlantState *copy = *state;
    if (copy == NULL && (copy = malloc(sizeof *copy)) == NULL) {
        LOG_ERROR(plant, "%s: out of memory", fmi("GetFMUstate"));
        return FMU_ERROR;
    }
    *copy = plant->s;
    *state = copy;
    return FMU_OK;
}

static FmuStatus set_state(void *instance, void *state) {
    Plant *plant = instance;
    if (state == NULL) {
        LOG_ERROR(plant, "%s: the FMU state is NULL", fmi("SetFMUstate"));
        return FMU_ERROR;
    }
    plant->s = *(const PlantState *)state;
    return FMU_OK;
}

static FmuStatus free_state(void *instance, void **state) {
    (void)instance;
    free(*state);
    *state = NULL;
    return FMU_OK;
}

static FmuStatus serialized_size(void *instance, void *state, size_t *size) {
    (void)instance, (void)state;
    *size = sizeof(StateHeader) + sizeof(PlantState);
    return FMU_OK;
}

static FmuStatus serialize(void *instance, void *state, unsigned char bytes[], size_t size) {
    Plant *plant = instance;
    StateHeader header = {STATE_MAGIC, STATE_VERSION, sizeof(PlantState)};
    if (state == NULL || bytes == NULL || size < sizeof header + sizeof(PlantState)) {
        LOG_ERROR(plant, "%s: needs a state and a buffer of %lu bytes, got %lu bytes", fmi("SerializeFMUstate"),
                  (unsigned long)(sizeof header + sizeof(PlantState)), (unsigned long)size);
        return FMU_ERROR;
    }
    memcpy(bytes, &header, sizeof header);
    memcpy(bytes + sizeof header, state, sizeof(PlantState));
    return FMU_OK;
}

static FmuStatus deserialize(void *instance, const unsigned char bytes[], size_t size, void **state) {
    Plant *plant = instance;
    StateHeader header;
    const char *function = FMU_FMI_VERSION == 2 ? "fmi2DeSerializeFMUstate" : "fmi3DeserializeFMUState";
    if (bytes == NULL || size != sizeof header + sizeof(PlantState)) {
        LOG_ERROR(plant, "%s: expected %lu bytes, got %lu", function,
                  (unsigned long)(sizeof header + sizeof(PlantState)), (unsigned long)size);
        return FMU_ERROR;
    }
    memcpy(&header, bytes, sizeof header);
    if (header.magic != STATE_MAGIC || header.version != STATE_VERSION || header.size != sizeof(PlantState)) {
        LOG_ERROR(plant, "%s: the bytes are not a serialized " AUV_MODEL_IDENTIFIER " state of this build", function);
        return FMU_ERROR;
    }
    PlantState *copy = *state;
    if (copy == NULL && (copy = malloc(sizeof *copy)) == NULL) {
        LOG_ERROR(plant, "%s: out of memory", function);
        return FMU_ERROR;
    }
    memcpy(copy, bytes + sizeof header, sizeof(PlantState));
    *state = copy;
    return FMU_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Co-simulation                                                                               */
/* ------------------------------------------------------------------------------------------ */

/* "the inputs not 0: tau.X = 1e+308, ..." (what drove a state out of range), or "every input is 0" */
static void nonzero_inputs(const Plant *plant, char *text, size_t size) {
    size_t used = (size_t)snprintf(text, size, "the inputs not 0: ");
    const size_t head = used;
    char a[40];
    for (int j = 0; j < AUV_N_INPUT && used + 1 < size; j++) {
        const double value = plant->s.real[AUV_VR_INPUT + j];
        if (value == 0.0) continue;
        fmu_format_double(a, sizeof a, value);
        used += (size_t)snprintf(text + used, size - used, "%s%s = %s", used > head ? ", " : "",
                                 AUV_REAL_NAMES[AUV_VR_INPUT + j], a);
    }
    if (used == head) snprintf(text, size, "every input is 0");
}

static FmuStatus do_step(void *instance, double t, double h, bool *event, bool *terminate_, bool *early) {
    Plant *plant = instance;
    PlantState *s = &plant->s;
    PlantInputs in;
    double x[N_X];
    char a[40], b[40], d[40], e[40], when[80], driven[400];
    (void)event, (void)terminate_, (void)early;

    fmu_format_double(a, sizeof a, t);
    fmu_format_double(b, sizeof b, h);
    snprintf(when, sizeof when, "at t = %s s", a);
    if (!inputs(plant, &in, when)) return FMU_ERROR; /* tau held, the current v_c + v_c_dot (s - t) over the step */
    const double max_substep = s->real[AUV_VR_MAX_SUBSTEP], limit = s->real[AUV_VR_MAX_SUBSTEPS];
    const double needed = plant_substeps_needed(h, max_substep);
    if (!(needed <= limit)) { /* the message of auv_model.parameters.SUBSTEP_LIMIT_MESSAGE */
        fmu_format_double(d, sizeof d, max_substep);
        fmu_format_double(e, sizeof e, limit);
        return fail(plant, "%s %s: " AUV_SUBSTEP_LIMIT_FORMAT, fmi("DoStep"), when, b, needed, d, e);
    }
    const long n = (long)needed;
    const double dt = h / (double)n;

    memcpy(x, &s->real[AUV_VR_STATE], sizeof x);
    for (long i = 0; i < n; i++) {
        double theta = 0.0;
        if (plant_rk4_step(&s->model, x, &in, 0.0 + (double)i * dt, dt, &theta) != PLANT_OK) {
            fmu_format_double(d, sizeof d, theta * DEGREES);
            fmu_format_double(b, sizeof b, t + (double)i * dt);
            return fail(plant, "pitch angle theta = %s deg at t = %s s is at the +-90 deg singularity of the zyx "
                        "Euler-angle kinematics (T_Theta is undefined there)", d, b);
        }
    }
    for (int j = 0; j < N_X; j++) {
        if (!isfinite(x[j])) {
            nonzero_inputs(plant, driven, sizeof driven);
            return fail(plant, "integration from t = %s s over %s s gave a non-finite state (%s is %s; %s)", a, b,
                        AUV_REAL_NAMES[AUV_VR_STATE + j], isnan(x[j]) ? "nan" : "inf", driven);
        }
    }
    memcpy(&s->real[AUV_VR_STATE], x, sizeof x);
    const int held = in.a_c[0] == 0.0 && in.a_c[1] == 0.0 && in.a_c[2] == 0.0;
    for (int j = 0; j < 3; j++) s->current[j] = held ? in.v_c[j] : in.v_c[j] + in.a_c[j] * h;
    publish(s);
    s->time = t + h;
    return FMU_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Model exchange                                                                              */
/* ------------------------------------------------------------------------------------------ */

static FmuStatus set_time(void *instance, double time) {
    Plant *plant = instance;
    char a[40];
    if (!isfinite(time)) {
        fmu_format_double(a, sizeof a, time);
        LOG_ERROR(plant, "%s: the time must be finite, got %s", fmi("SetTime"), a);
        return FMU_ERROR;
    }
    plant->s.time = time;
    return FMU_OK;
}

static int check_count(const Plant *plant, const char *function, size_t n, size_t expected, const char *what) {
    if (n == expected) return 1;
    LOG_ERROR(plant, "%s: %zu %s given, the FMU has %zu", function, n, what, expected);
    return 0;
}

static FmuStatus set_continuous_states(void *instance, const double x[], size_t nx) {
    Plant *plant = instance;
    const char *function = fmi("SetContinuousStates");
    if (!check_count(plant, function, nx, N_X, "continuous states")) return FMU_ERROR;
    memcpy(&plant->s.real[AUV_VR_STATE], x, N_X * sizeof *x);
    return FMU_OK;
}

static FmuStatus get_continuous_states(void *instance, double x[], size_t nx) {
    Plant *plant = instance;
    const char *function = fmi("GetContinuousStates");
    if (!check_count(plant, function, nx, N_X, "continuous states")) return FMU_ERROR;
    memcpy(x, &plant->s.real[is_pre_initialization(plant) ? AUV_VR_STATE0 : AUV_VR_STATE], N_X * sizeof *x);
    return FMU_OK;
}

static FmuStatus get_derivatives(void *instance, double dx[], size_t nx) {
    Plant *plant = instance;
    const char *function = (FMU_FMI_VERSION == 2 ? "fmi2GetDerivatives" : "fmi3GetContinuousStateDerivatives");
    if (!check_count(plant, function, nx, N_X, "state derivatives")) return FMU_ERROR;
    return derivatives(plant, dx, function);
}

static FmuStatus get_nominals(void *instance, double nominals[], size_t nx) {
    Plant *plant = instance;
    if (!check_count(plant, fmi("GetNominalsOfContinuousStates"), nx, N_X, "nominals")) return FMU_ERROR;
    for (size_t i = 0; i < nx; i++) nominals[i] = 1.0;
    return FMU_OK;
}

static FmuStatus number_of_continuous_states(void *instance, size_t *nx) {
    (void)instance;
    *nx = N_X;
    return FMU_OK;
}

const FmuModel FMU_MODEL = {
    .instantiate = instantiate,
    .free_instance = free_instance,
    .set_debug_logging = set_debug_logging,
    .setup_experiment = setup_experiment,
    .enter_initialization_mode = fmu_nothing_to_do,
    .exit_initialization_mode = exit_initialization_mode,
    .terminate = fmu_nothing_to_do,
    .reset = reset,
    .get_float64 = get_float64, .set_float64 = set_float64,
    .get_int32 = get_int32, .set_int32 = set_int32,
    .get_int64 = get_int64, .set_int64 = set_int64,
    .get_uint64 = get_uint64, .set_uint64 = set_uint64,
    .get_boolean = get_boolean, .set_boolean = set_boolean,
    .get_string = get_string, .set_string = set_string,
    .get_state = get_state,
    .set_state = set_state,
    .free_state = free_state,
    .serialized_size = serialized_size,
    .serialize = serialize,
    .deserialize = deserialize,
    .do_step = do_step,
    .enter_event_mode = fmu_nothing_to_do,
    .update_discrete_states = fmu_no_discrete_states,
    .enter_continuous_time_mode = fmu_nothing_to_do,
    .completed_integrator_step = fmu_no_step_event,
    .set_time = set_time,
    .set_continuous_states = set_continuous_states,
    .get_continuous_states = get_continuous_states,
    .get_derivatives = get_derivatives,
    .get_nominals = get_nominals,
    .get_event_indicators = fmu_get_no_event_indicators,
    .number_of_continuous_states = number_of_continuous_states,
    .number_of_event_indicators = fmu_no_event_indicators,
};
