/* fmu_core.h: the version-neutral core of the project's native FMUs.
 *
 * In the shape of the FMI project's Reference FMUs: one file per standard (fmi2_functions.c,
 * fmi3_functions.c) turns the standard's calls into calls of a model, FMU_MODEL below, with the
 * core's own status type; a model includes no FMI header and has no FMI version in its code.
 * Two models use it: the bridge to the slave classes of the Python FMUs (python_bridge.c) and
 * the native plant (plant_fmu.c). A function a model leaves NULL is refused by the per-standard
 * file with an error naming it; the functions no model has are stubs generated from the one
 * list in fmi_unsupported.h.
 *
 * A model instance begins with its FmuHost (the first member of its struct), so that the
 * per-standard files can log for any instance and keep its place in the FMI state machine: the
 * core, not the model, decides whether a call is allowed in the instance's state (the tables of
 * allowed states are the standards', in each per-standard file), moves the instance on after a
 * call, checks that a co-simulation step starts at the instance's own time, and keeps the state
 * and time with every saved FMU state. A model sees only calls the standard allows.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* the statuses of both standards, with their values */
typedef enum { FMU_OK, FMU_WARNING, FMU_DISCARD, FMU_ERROR, FMU_FATAL } FmuStatus;

typedef enum { FMU_CO_SIMULATION, FMU_MODEL_EXCHANGE } FmuInterface;

/* The states of both standards' state machines (co-simulation and model exchange). A call of an
 * FMI function is allowed in a set of them: FMU_IN(a) | FMU_IN(b) | ... */
typedef enum {
    FMU_STATE_INSTANTIATED,   /* after instantiation or reset */
    FMU_STATE_INITIALIZATION, /* between Enter- and ExitInitializationMode */
    FMU_STATE_STEP,           /* co-simulation: a step is complete (FMI 2.0 stepComplete, FMI 3.0 Step Mode) */
    FMU_STATE_STEP_FAILED,    /* co-simulation: a step was discarded */
    FMU_STATE_EVENT,          /* model exchange: Event Mode */
    FMU_STATE_CONTINUOUS,     /* model exchange: Continuous-Time Mode */
    FMU_STATE_TERMINATED,     /* after Terminate */
    FMU_STATE_ERROR,          /* a call returned an error: only free, reset or a saved FMU state may follow */
    FMU_STATE_FATAL,          /* a call returned fatal: only free may follow */
    FMU_STATES
} FmuState;

#define FMU_IN(state) (1u << (state))
/* the states as sets, for the per-standard tables */
#define FMU_INSTANTIATED FMU_IN(FMU_STATE_INSTANTIATED)
#define FMU_INITIALIZATION FMU_IN(FMU_STATE_INITIALIZATION)
#define FMU_STEP FMU_IN(FMU_STATE_STEP)
#define FMU_STEP_FAILED FMU_IN(FMU_STATE_STEP_FAILED)
#define FMU_EVENT FMU_IN(FMU_STATE_EVENT)
#define FMU_CONTINUOUS FMU_IN(FMU_STATE_CONTINUOUS)
#define FMU_TERMINATED FMU_IN(FMU_STATE_TERMINATED)
#define FMU_ERRORED FMU_IN(FMU_STATE_ERROR)
/* every state but fatal */
#define FMU_ANY_STATE ((1u << FMU_STATES) - 1u - FMU_IN(FMU_STATE_FATAL))
/* the state is not changed by a call */
#define FMU_SAME_STATE FMU_STATES

typedef struct FmuHost FmuHost;

/* The host's logger, as the per-standard file calls it: the message is plain text. */
typedef void FmuLogger(const FmuHost *host, FmuStatus status, const char *category, const char *message);

struct FmuHost {
    FmuLogger *log;      /* NULL: the host gave no logger */
    void (*logger)(void); /* the host's function, of the standard's type */
    void *environment;   /* the host's pointer, given back to its logger */
    char *instance_name; /* owned: fmu_host_free releases it */
    bool logging_on;     /* debug logging, as set by the host */
    /* kept by the per-standard files and the core, read by the model */
    FmuInterface interface; /* what the instance was instantiated for */
    FmuState state;         /* its place in the FMI state machine */
    double time;            /* co-simulation: the instance's own time (a step must start there); model exchange:
                             * the time last set */
};

/* The FMI version the library implements (2 or 3): defined by the per-standard file. */
extern const int FMU_FMI_VERSION;

/* What a model provides; NULL for a function it does not have. Value references are the
 * model's, arrays hold scalar variables (one value per reference). */
typedef struct {
    /* instances: `host` is copied; `token` is the GUID (FMI 2.0) or instantiation token */
    void *(*instantiate)(const FmuHost *host, FmuInterface interface, const char *token, const char *resources,
                         bool visible);
    void (*free_instance)(void *instance);
    FmuStatus (*set_debug_logging)(void *instance, bool on, size_t n, const char *const categories[]);
    FmuStatus (*setup_experiment)(void *instance, bool tolerance_defined, double tolerance, double start,
                                  bool stop_defined, double stop);
    FmuStatus (*enter_initialization_mode)(void *instance);
    FmuStatus (*exit_initialization_mode)(void *instance);
    FmuStatus (*terminate)(void *instance);
    FmuStatus (*reset)(void *instance);

    /* variables */
    FmuStatus (*get_float64)(void *instance, const unsigned int vr[], size_t n, double values[]);
    FmuStatus (*set_float64)(void *instance, const unsigned int vr[], size_t n, const double values[]);
    FmuStatus (*get_int32)(void *instance, const unsigned int vr[], size_t n, int32_t values[]);
    FmuStatus (*set_int32)(void *instance, const unsigned int vr[], size_t n, const int32_t values[]);
    FmuStatus (*get_int64)(void *instance, const unsigned int vr[], size_t n, int64_t values[]);
    FmuStatus (*set_int64)(void *instance, const unsigned int vr[], size_t n, const int64_t values[]);
    FmuStatus (*get_uint64)(void *instance, const unsigned int vr[], size_t n, uint64_t values[]);
    FmuStatus (*set_uint64)(void *instance, const unsigned int vr[], size_t n, const uint64_t values[]);
    FmuStatus (*get_boolean)(void *instance, const unsigned int vr[], size_t n, bool values[]);
    FmuStatus (*set_boolean)(void *instance, const unsigned int vr[], size_t n, const bool values[]);
    /* the strings stay valid until the next get_string of the instance */
    FmuStatus (*get_string)(void *instance, const unsigned int vr[], size_t n, const char *values[]);
    FmuStatus (*set_string)(void *instance, const unsigned int vr[], size_t n, const char *const values[]);

    /* FMU state: *state is NULL or a state of this model, reused */
    FmuStatus (*get_state)(void *instance, void **state);
    FmuStatus (*set_state)(void *instance, void *state);
    FmuStatus (*free_state)(void *instance, void **state);
    FmuStatus (*serialized_size)(void *instance, void *state, size_t *size);
    FmuStatus (*serialize)(void *instance, void *state, unsigned char bytes[], size_t size);
    FmuStatus (*deserialize)(void *instance, const unsigned char bytes[], size_t size, void **state);

    /* co-simulation (the core has checked that t is the instance's time and h > 0); the flags may be
     * NULL (FMI 2.0 has none) */
    FmuStatus (*do_step)(void *instance, double t, double h, bool *event_needed, bool *terminate,
                         bool *early_return);

    /* model exchange */
    FmuStatus (*enter_event_mode)(void *instance);
    FmuStatus (*update_discrete_states)(void *instance, bool *update_again, bool *terminate,
                                        bool *nominals_changed, bool *values_changed, bool *next_time_defined,
                                        double *next_time);
    FmuStatus (*enter_continuous_time_mode)(void *instance);
    FmuStatus (*completed_integrator_step)(void *instance, bool *enter_event_mode, bool *terminate);
    FmuStatus (*set_time)(void *instance, double time);
    FmuStatus (*set_continuous_states)(void *instance, const double x[], size_t nx);
    FmuStatus (*get_continuous_states)(void *instance, double x[], size_t nx);
    FmuStatus (*get_derivatives)(void *instance, double dx[], size_t nx);
    FmuStatus (*get_nominals)(void *instance, double nominals[], size_t nx);
    FmuStatus (*get_event_indicators)(void *instance, double z[], size_t nz);
    FmuStatus (*number_of_continuous_states)(void *instance, size_t *nx);
    FmuStatus (*number_of_event_indicators)(void *instance, size_t *nz);
} FmuModel;

/* The model of the library (python_bridge.c or plant_fmu.c). */
extern const FmuModel FMU_MODEL;

/* ------------------------------------------------------------------------- the state machine */

/* "instantiated", "initialization mode", ... */
const char *fmu_state_name(FmuState state);
/* 1 if `function` may be called in the instance's state, one of `allowed` (FMU_IN bits); else 0 after
 * logging an error naming the function, the state and the states it is allowed in (the state is kept) */
int fmu_allowed(FmuHost *host, const char *function, unsigned int allowed);
/* the instance's state after a call that returned `status`: an error or fatal status leads to the
 * error or fatal state, a discarded step (`step` true) to the failed step, otherwise `next` (or the
 * state is kept, FMU_SAME_STATE); returns `status` */
FmuStatus fmu_after(FmuHost *host, FmuStatus status, FmuState next, bool step);
/* 1 if a co-simulation step from `t` over `h` may start: h a finite number > 0 and t the instance's own
 * time (to within the rounding of t0 + k h against t_k + h); else 0 after logging why */
int fmu_step_starts(FmuHost *host, const char *function, double t, double h);

/* The FMU state as the host sees it: the core's part (state and time) and the model's. The per-standard
 * files call these in place of the model's functions of the same names. */
FmuStatus fmu_get_state(FmuHost *host, void **state);
FmuStatus fmu_set_state(FmuHost *host, void *state);
FmuStatus fmu_free_state(FmuHost *host, void **state);
FmuStatus fmu_serialized_size(FmuHost *host, void *state, size_t *size);
FmuStatus fmu_serialize(FmuHost *host, void *state, unsigned char bytes[], size_t size);
FmuStatus fmu_deserialize(FmuHost *host, const unsigned char bytes[], size_t size, void **state);

/* The model-exchange functions of a model without events (no discrete states, no time or step events,
 * no event indicators) and of a change of state with nothing for the model to do: a model puts them
 * into its FMU_MODEL table. */
FmuStatus fmu_nothing_to_do(void *instance);
FmuStatus fmu_no_discrete_states(void *instance, bool *update_again, bool *terminate, bool *nominals_changed,
                                 bool *values_changed, bool *next_time_defined, double *next_time);
FmuStatus fmu_no_step_event(void *instance, bool *enter_event_mode, bool *terminate);
FmuStatus fmu_no_event_indicators(void *instance, size_t *nz);
FmuStatus fmu_get_no_event_indicators(void *instance, double z[], size_t nz);

/* ------------------------------------------------------------------------------ helpers */

/* "logAll", "logStatusWarning", ... for a status */
const char *fmu_category(FmuStatus status);
/* send a message to the host's logger now (plain text) */
void fmu_emit(const FmuHost *host, FmuStatus status, const char *category, const char *message);
/* printf into the host's logger with the category of the status */
void fmu_logf(const FmuHost *host, FmuStatus status, const char *format, ...)
    __attribute__((format(printf, 3, 4)));
void fmu_vlogf(const FmuHost *host, FmuStatus status, const char *format, va_list args);
/* the error of a function a model does not have; FMU_ERROR */
FmuStatus fmu_unsupported(const FmuHost *host, const char *function);
/* a copy of the host's description with its own instance name; 0 when out of memory */
int fmu_host_copy(FmuHost *to, const FmuHost *from);
void fmu_host_free(FmuHost *host);
/* The shortest text that reads back as x: fixed notation for 1e-5 <= |x| < 1e16, else an
 * exponent (like Python's repr, without a trailing ".0"). */
void fmu_format_double(char *buf, size_t size, double x);

/* a malloc'd copy of s ("" for NULL) */
char *fmu_copy_text(const char *s);
/* "file:///a/b%20c/" or "file:/a/b" -> "/a/b c"; a plain path stays as it is; no trailing '/' */
char *fmu_path_of_uri(const char *uri);

#endif /* FMU_CORE_H */
