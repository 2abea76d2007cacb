/* fmu_core.c: the helpers of the version-neutral core (fmu_core.h) that every model uses. */
#include "fmu_core.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *fmu_category(FmuStatus status) {
    switch (status) {
    case FMU_OK: return "logAll";
    case FMU_WARNING: return "logStatusWarning";
    case FMU_DISCARD: return "logStatusDiscard";
    case FMU_ERROR: return "logStatusError";
    default: return "logStatusFatal";
    }
}

void fmu_emit(const FmuHost *host, FmuStatus status, const char *category, const char *message) {
    if (host && host->log) host->log(host, status, category, message);
}

void fmu_vlogf(const FmuHost *host, FmuStatus status, const char *format, va_list args) {
    char message[4096];
    vsnprintf(message, sizeof message, format, args);
    fmu_emit(host, status, fmu_category(status), message);
}

void fmu_logf(const FmuHost *host, FmuStatus status, const char *format, ...) {
    va_list args;
    va_start(args, format);
    fmu_vlogf(host, status, format, args);
    va_end(args);
}

FmuStatus fmu_unsupported(const FmuHost *host, const char *function) {
    fmu_logf(host, FMU_ERROR, "%s is not supported by this FMU", function);
    return FMU_ERROR;
}

char *fmu_copy_text(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *out = malloc(n);
    if (out) memcpy(out, s ? s : "", n);
    return out;
}

int fmu_host_copy(FmuHost *to, const FmuHost *from) {
    *to = *from;
    to->instance_name = fmu_copy_text(from->instance_name);
    return to->instance_name != NULL;
}

void fmu_host_free(FmuHost *host) {
    free(host->instance_name);
    host->instance_name = NULL;
}

char *fmu_path_of_uri(const char *uri) {
    if (!uri) return NULL;
    const char *p = uri;
    int is_uri = 1;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    } else {
        is_uri = 0; /* FMI 3.0 passes a native path, where '%' is just a character */
    }
    char *out = malloc(strlen(p) + 1), *o = out;
    if (!out) return NULL;
    for (; *p; p++) {
        if (is_uri && p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            char hex[3] = {p[1], p[2], 0};
            *o++ = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = '\0';
    while (o > out + 1 && o[-1] == '/') *--o = '\0';
    return out;
}

void fmu_format_double(char *buf, size_t size, double x) {
    int digits;
    if (isnan(x)) {
        snprintf(buf, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(buf, size, x > 0 ? "inf" : "-inf");
        return;
    }
    for (digits = 1; digits < 17; digits++) {
        snprintf(buf, size, "%.*e", digits - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    snprintf(buf, size, "%.*e", digits - 1, x);
    const char *e = strchr(buf, 'e');
    const int exponent = e != NULL ? (int)strtol(e + 1, NULL, 10) : 0;
    if (exponent >= -5 && exponent < 16) {
        const int decimals = digits - 1 - exponent;
        snprintf(buf, size, "%.*f", decimals > 0 ? decimals : 0, x);
    }
}

/* ------------------------------------------------------------------------- the state machine */

const char *fmu_state_name(FmuState state) {
    switch (state) {
    case FMU_STATE_INSTANTIATED: return "instantiated";
    case FMU_STATE_INITIALIZATION: return "initialization mode";
    case FMU_STATE_STEP: return FMU_FMI_VERSION == 2 ? "step complete" : "step mode";
    case FMU_STATE_STEP_FAILED: return "step failed (a step was discarded)";
    case FMU_STATE_EVENT: return "event mode";
    case FMU_STATE_CONTINUOUS: return "continuous-time mode";
    case FMU_STATE_TERMINATED: return "terminated";
    case FMU_STATE_ERROR: return "the error state (a call returned an error)";
    case FMU_STATE_FATAL: return "the fatal state (a call returned fatal)";
    default: return "an unknown state";
    }
}

#define CO_SIMULATION_STATES (FMU_IN(FMU_STATE_STEP) | FMU_IN(FMU_STATE_STEP_FAILED))
#define MODEL_EXCHANGE_STATES (FMU_IN(FMU_STATE_EVENT) | FMU_IN(FMU_STATE_CONTINUOUS))

int fmu_allowed(FmuHost *host, const char *function, unsigned int allowed) {
    if (allowed & FMU_IN(host->state)) return 1;
    const unsigned int own = host->interface == FMU_MODEL_EXCHANGE ? MODEL_EXCHANGE_STATES : CO_SIMULATION_STATES;
    const unsigned int other = host->interface == FMU_MODEL_EXCHANGE ? CO_SIMULATION_STATES : MODEL_EXCHANGE_STATES;
    if ((allowed & other) && !(allowed & ~other)) {
        fmu_logf(host, FMU_ERROR, "%s is not allowed: it is a %s function and the instance was instantiated for %s",
                 function, host->interface == FMU_MODEL_EXCHANGE ? "co-simulation" : "model-exchange",
                 host->interface == FMU_MODEL_EXCHANGE ? "model exchange" : "co-simulation");
        return 0;
    }
    char states[400] = "";
    size_t used = 0;
    for (int s = 0; s < FMU_STATES && used < sizeof states; s++) {
        if (!(allowed & FMU_IN(s)) || (FMU_IN(s) & other) || s == FMU_STATE_ERROR || s == FMU_STATE_FATAL) continue;
        used += (size_t)snprintf(states + used, sizeof states - used, "%s%s", used ? ", " : "",
                                 fmu_state_name((FmuState)s));
    }
    (void)own;
    fmu_logf(host, FMU_ERROR, "%s is not allowed in %s (allowed in: %s)", function, fmu_state_name(host->state),
             used ? states : "no state of this instance");
    return 0;
}

FmuStatus fmu_after(FmuHost *host, FmuStatus status, FmuState next, bool step) {
    if (status == FMU_FATAL) host->state = FMU_STATE_FATAL;
    else if (status == FMU_ERROR) host->state = FMU_STATE_ERROR;
    else if (status == FMU_DISCARD && step) host->state = FMU_STATE_STEP_FAILED;
    else if (status <= FMU_WARNING && next != FMU_SAME_STATE) host->state = next;
    return status;
}

int fmu_step_starts(FmuHost *host, const char *function, double t, double h) {
    if (!(h > 0.0 && isfinite(h))) {
        char a[40], b[40];
        fmu_format_double(a, sizeof a, t);
        fmu_format_double(b, sizeof b, h);
        fmu_logf(host, FMU_ERROR, "%s at t = %s s: the communication step size must be a finite number > 0 s, got %s",
                 function, a, b);
        return 0;
    }
    /* t0 + k h and t_k + h differ by a few units in the last place; any other time is another time */
    const double scale = fabs(host->time) > 1.0 ? fabs(host->time) : 1.0, tolerance = 1e-12 * scale;
    if (!(fabs(t - host->time) <= tolerance)) {
        char a[40], b[40];
        fmu_format_double(a, sizeof a, t);
        fmu_format_double(b, sizeof b, host->time);
        fmu_logf(host, FMU_ERROR, "%s: the step starts at t = %s s, but the instance is at t = %s s (a step starts "
                 "where the last one ended, or at the start time; to go back, set a saved FMU state)", function, a, b);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------------ FMU state */

/* A saved FMU state: the core's part, and the model's (its own object). */
typedef struct {
    unsigned int magic;
    FmuState state;
    double time;
    void *model;
} SavedState;

/* ... and its serialized head, before the model's bytes */
typedef struct {
    unsigned int magic;
    unsigned int version;
    int state;
    int interface;
    double time;
    unsigned long long model_size;
} SavedHead;

#define SAVED_MAGIC 0x45524f43u /* "CORE" */
#define SAVED_VERSION 1u

static SavedState *saved_of(FmuHost *host, void *state, const char *function) {
    SavedState *saved = state;
    if (saved == NULL || saved->magic != SAVED_MAGIC) {
        fmu_logf(host, FMU_ERROR, "%s: %s", function, saved == NULL ? "the FMU state is NULL"
                                                                    : "not an FMU state of this FMU");
        return NULL;
    }
    return saved;
}

#define FMI(name) (FMU_FMI_VERSION == 2 ? "fmi2" name : "fmi3" name)

FmuStatus fmu_get_state(FmuHost *host, void **state) {
    SavedState *saved = *state;
    if (saved != NULL && !saved_of(host, saved, FMI("GetFMUstate"))) return FMU_ERROR;
    if (saved == NULL) {
        saved = calloc(1, sizeof *saved);
        if (!saved) {
            fmu_logf(host, FMU_ERROR, "%s: out of memory", FMI("GetFMUstate"));
            return FMU_ERROR;
        }
        saved->magic = SAVED_MAGIC;
    }
    FmuStatus status = FMU_MODEL.get_state(host, &saved->model);
    if (status > FMU_WARNING) {
        if (saved != *state) {
            if (saved->model) FMU_MODEL.free_state(host, &saved->model);
            free(saved);
        }
        return status;
    }
    saved->state = host->state;
    saved->time = host->time;
    *state = saved;
    return status;
}

FmuStatus fmu_set_state(FmuHost *host, void *state) {
    SavedState *saved = saved_of(host, state, FMI("SetFMUstate"));
    if (!saved) return FMU_ERROR;
    FmuStatus status = FMU_MODEL.set_state(host, saved->model);
    if (status <= FMU_WARNING) {
        host->state = saved->state;
        host->time = saved->time;
    }
    return status;
}

FmuStatus fmu_free_state(FmuHost *host, void **state) {
    if (*state == NULL) return FMU_OK;
    SavedState *saved = saved_of(host, *state, FMI("FreeFMUstate"));
    if (!saved) return FMU_ERROR;
    FmuStatus status = saved->model ? FMU_MODEL.free_state(host, &saved->model) : FMU_OK;
    saved->magic = 0;
    free(saved);
    *state = NULL;
    return status;
}

FmuStatus fmu_serialized_size(FmuHost *host, void *state, size_t *size) {
    SavedState *saved = saved_of(host, state, FMI("SerializedFMUstateSize"));
    if (!saved) return FMU_ERROR;
    size_t model = 0;
    FmuStatus status = FMU_MODEL.serialized_size(host, saved->model, &model);
    *size = sizeof(SavedHead) + model;
    return status;
}

FmuStatus fmu_serialize(FmuHost *host, void *state, unsigned char bytes[], size_t size) {
    SavedState *saved = saved_of(host, state, FMI("SerializeFMUstate"));
    if (!saved) return FMU_ERROR;
    size_t model = 0;
    FmuStatus status = FMU_MODEL.serialized_size(host, saved->model, &model);
    if (status > FMU_WARNING) return status;
    if (size < sizeof(SavedHead) + model) {
        fmu_logf(host, FMU_ERROR, "%s: the state needs %zu bytes, the buffer has %zu", FMI("SerializeFMUstate"),
                 sizeof(SavedHead) + model, size);
        return FMU_ERROR;
    }
    SavedHead head = {SAVED_MAGIC, SAVED_VERSION, (int)saved->state, (int)host->interface, saved->time,
                      (unsigned long long)model};
    memcpy(bytes, &head, sizeof head);
    return FMU_MODEL.serialize(host, saved->model, bytes + sizeof head, model);
}

FmuStatus fmu_deserialize(FmuHost *host, const unsigned char bytes[], size_t size, void **state) {
    const char *function = FMU_FMI_VERSION == 2 ? "fmi2DeSerializeFMUstate" : "fmi3DeserializeFMUState";
    SavedHead head;
    if (size < sizeof head) {
        fmu_logf(host, FMU_ERROR, "%s: %zu bytes are not a serialized FMU state of this FMU", function, size);
        return FMU_ERROR;
    }
    memcpy(&head, bytes, sizeof head);
    if (head.magic != SAVED_MAGIC || head.version != SAVED_VERSION || head.model_size > size - sizeof head ||
        head.state < 0 || head.state >= FMU_STATES || head.interface != (int)host->interface) {
        fmu_logf(host, FMU_ERROR, "%s: the bytes are not a serialized FMU state of this FMU%s", function,
                 head.magic == SAVED_MAGIC && head.interface != (int)host->interface
                     ? " (they were saved by an instance of its other interface)" : "");
        return FMU_ERROR;
    }
    SavedState *saved = *state;
    if (saved != NULL && !saved_of(host, saved, function)) return FMU_ERROR;
    SavedState *made = NULL;
    if (saved == NULL) {
        saved = made = calloc(1, sizeof *saved);
        if (!saved) {
            fmu_logf(host, FMU_ERROR, "%s: out of memory", function);
            return FMU_ERROR;
        }
        saved->magic = SAVED_MAGIC;
    }
    FmuStatus status = FMU_MODEL.deserialize(host, bytes + sizeof head, (size_t)head.model_size, &saved->model);
    if (status > FMU_WARNING) {
        free(made);
        return status;
    }
    saved->state = (FmuState)head.state;
    saved->time = head.time;
    *state = saved;
    return status;
}

/* ------------------------------------------------------------------------- no events */

FmuStatus fmu_nothing_to_do(void *instance) {
    (void)instance;
    return FMU_OK;
}

FmuStatus fmu_no_discrete_states(void *instance, bool *update_again, bool *terminate, bool *nominals_changed,
                                 bool *values_changed, bool *next_time_defined, double *next_time) {
    (void)instance;
    *update_again = *terminate = *nominals_changed = *values_changed = *next_time_defined = false;
    *next_time = 0.0;
    return FMU_OK;
}

FmuStatus fmu_no_step_event(void *instance, bool *enter_event_mode, bool *terminate) {
    (void)instance;
    *enter_event_mode = *terminate = false;
    return FMU_OK;
}

FmuStatus fmu_no_event_indicators(void *instance, size_t *nz) {
    (void)instance;
    *nz = 0;
    return FMU_OK;
}

FmuStatus fmu_get_no_event_indicators(void *instance, double z[], size_t nz) {
    (void)z;
    if (nz == 0) return FMU_OK;
    fmu_logf(instance, FMU_ERROR, "%s: %zu event indicators asked for, the FMU has none",
             FMU_FMI_VERSION == 2 ? "fmi2GetEventIndicators" : "fmi3GetEventIndicators", nz);
    return FMU_ERROR;
}
