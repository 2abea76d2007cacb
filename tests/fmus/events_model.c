/* events_model.c: a test model of the project's native core (fmu_core.h) for model exchange with
 * events: one state x, dx/dt = -x, an output y = x, and a Real parameter `mode` choosing what the
 * FMU asks of its importer: 0 nothing, 1 a time event at t = 1 (announced in the event iteration of
 * initialization), 2 a step event (CompletedIntegratorStep asks for event mode once t >= 1), 3 to
 * terminate (CompletedIntegratorStep, t >= 1). Value references: 0 y, 1 der(x), 2 mode. Built with
 * fmu_core.c and fmi2_functions.c by tests/test_model_exchange.py. */
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

typedef struct {
    FmuHost host;
    double x, time, mode;
} Model;

static void *instantiate(const FmuHost *host, FmuInterface interface, const char *token, const char *resources,
                         bool visible) {
    (void)interface, (void)token, (void)resources, (void)visible;
    Model *m = calloc(1, sizeof *m);
    if (m && !fmu_host_copy(&m->host, host)) {
        free(m);
        return NULL;
    }
    if (m) m->x = 1.0;
    return m;
}

static void free_instance(void *instance) {
    fmu_host_free(&((Model *)instance)->host);
    free(instance);
}

static FmuStatus setup_experiment(void *instance, bool tolerance_defined, double tolerance, double start,
                                  bool stop_defined, double stop) {
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    ((Model *)instance)->time = start;
    return FMU_OK;
}

static FmuStatus get_float64(void *instance, const unsigned int vr[], size_t n, double values[]) {
    Model *m = instance;
    for (size_t i = 0; i < n; i++) values[i] = vr[i] == 0 ? m->x : vr[i] == 1 ? -m->x : m->mode;
    return FMU_OK;
}

static FmuStatus set_float64(void *instance, const unsigned int vr[], size_t n, const double values[]) {
    Model *m = instance;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 2) {
            fmu_logf(&m->host, FMU_ERROR, "value reference %u cannot be set", vr[i]);
            return FMU_ERROR;
        }
        m->mode = values[i];
    }
    return FMU_OK;
}

static FmuStatus update_discrete_states(void *instance, bool *again, bool *terminate, bool *nominals, bool *values,
                                        bool *next_defined, double *next) {
    Model *m = instance;
    *again = *terminate = *nominals = *values = false;
    *next_defined = m->mode == 1.0 && m->time < 1.0;
    *next = 1.0;
    return FMU_OK;
}

static FmuStatus completed_integrator_step(void *instance, bool *enter_event, bool *terminate) {
    Model *m = instance;
    *enter_event = m->mode == 2.0 && m->time >= 1.0;
    *terminate = m->mode == 3.0 && m->time >= 1.0;
    return FMU_OK;
}

static FmuStatus set_time(void *instance, double time) {
    ((Model *)instance)->time = time;
    return FMU_OK;
}

static FmuStatus set_states(void *instance, const double x[], size_t nx) {
    (void)nx;
    ((Model *)instance)->x = x[0];
    return FMU_OK;
}

static FmuStatus get_states(void *instance, double x[], size_t nx) {
    (void)nx;
    x[0] = ((Model *)instance)->x;
    return FMU_OK;
}

static FmuStatus get_derivatives(void *instance, double dx[], size_t nx) {
    (void)nx;
    dx[0] = -((Model *)instance)->x;
    return FMU_OK;
}

static FmuStatus get_nominals(void *instance, double nominals[], size_t nx) {
    (void)instance, (void)nx;
    nominals[0] = 1.0;
    return FMU_OK;
}

const FmuModel FMU_MODEL = {
    .instantiate = instantiate,
    .free_instance = free_instance,
    .setup_experiment = setup_experiment,
    .enter_initialization_mode = fmu_nothing_to_do,
    .exit_initialization_mode = fmu_nothing_to_do,
    .terminate = fmu_nothing_to_do,
    .reset = fmu_nothing_to_do,
    .get_float64 = get_float64,
    .set_float64 = set_float64,
    .enter_event_mode = fmu_nothing_to_do,
    .update_discrete_states = update_discrete_states,
    .enter_continuous_time_mode = fmu_nothing_to_do,
    .completed_integrator_step = completed_integrator_step,
    .set_time = set_time,
    .set_continuous_states = set_states,
    .get_continuous_states = get_states,
    .get_derivatives = get_derivatives,
    .get_nominals = get_nominals,
};
