/* fmi3_host: a minimal FMI 3.0 co-simulation importer, the way a third-party tool uses an FMU.
 *
 *   fmi3_host LIBRARY RESOURCES_DIR TOKEN CYCLES STEPS [VR=VALUE ...] [VR ...]
 *
 * Each cycle: dlopen LIBRARY, fmi3InstantiateCoSimulation (resource path RESOURCES_DIR/),
 * enter initialization, set the Reals VR=VALUE, exit initialization, STEPS x fmi3DoStep (h = 0.05 s), print the Float64 VR ... as
 * "t=<time> vr<VR>=<value> ...", fmi3Terminate, fmi3FreeInstance, dlclose. Then exit(0).
 * Messages of the FMU's logger go to stderr as "[status category] message" (and a line "the logger
 * was called with the GIL held" if it was).
 * Exit status: 0 on success, 2 for bad arguments or a library that does not load, 3 when
 * the instantiation returns NULL, 4 when an FMI function returns fmi3Error or worse.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "host_args.h"

static const char *status_name(fmi3Status s) {
    switch (s) {
    case fmi3OK: return "ok";
    case fmi3Warning: return "warning";
    case fmi3Discard: return "discard";
    case fmi3Error: return "error";
    default: return "fatal";
    }
}

/* 1 if the calling thread holds the GIL of a Python in the process (an FMU that calls the
 * logger from inside Python can deadlock a host whose logger waits for another thread) */
static int gil_held(void) {
    int (*check)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Check");
    return check && check();
}

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    if (gil_held()) fprintf(stderr, "fmi3_host: the logger was called with the GIL held\n");
    fprintf(stderr, "[%s %s] %s\n", status_name(status), category ? category : "", message ? message : "");
}

#define LOAD(name)                                                                      \
    fmi3##name##TYPE *name = (fmi3##name##TYPE *)dlsym(lib, "fmi3" #name);              \
    if (!name) { fprintf(stderr, "fmi3_host: fmi3" #name " not found\n"); return 2; }

#define CHECK(call)                                                                     \
    do { fmi3Status s_ = (call);                                                        \
         if (s_ > fmi3Warning) { fprintf(stderr, "fmi3_host: %s returned %s\n", #call, status_name(s_)); \
                                 return 4; } } while (0)

static fmi3ValueReference set_vr[HOST_ARGS_MAX];
static double set_value[HOST_ARGS_MAX];
static int n_set = 0;

static int cycle(const char *library, const char *resources, const char *token, int steps,
                 int n_vr, const fmi3ValueReference *vr) {
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "fmi3_host: %s\n", dlerror()); return 2; }
    LOAD(InstantiateCoSimulation) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(DoStep) LOAD(GetFloat64) LOAD(SetFloat64) LOAD(Terminate) LOAD(FreeInstance)
    fmi3Instance c = InstantiateCoSimulation("instance", token, resources, fmi3False, fmi3False, fmi3False,
                                             fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3_host: fmi3InstantiateCoSimulation returned NULL\n"); dlclose(lib); return 3; }
    const double h = 0.05;
    CHECK(EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    if (n_set > 0) CHECK(SetFloat64(c, set_vr, (size_t)n_set, set_value, (size_t)n_set));
    CHECK(ExitInitializationMode(c));
    for (int k = 0; k < steps; k++) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        double last = 0.0;
        CHECK(DoStep(c, k * h, h, fmi3True, &event, &terminate, &early, &last));
    }
    if (n_vr > 0) {
        double values[64];
        CHECK(GetFloat64(c, vr, (size_t)n_vr, values, (size_t)n_vr));
        printf("t=%.17g", steps * h);
        for (int i = 0; i < n_vr; i++) printf(" vr%u=%.17g", vr[i], values[i]);
        printf("\n");
        fflush(stdout);
    }
    CHECK(Terminate(c));
    FreeInstance(c);
    if (dlclose(lib) != 0) { fprintf(stderr, "fmi3_host: dlclose: %s\n", dlerror()); return 2; }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s LIBRARY RESOURCES_DIR TOKEN CYCLES STEPS [VR=VALUE ...] [VR ...]\n", argv[0]);
        return 2;
    }
    char resources[4096];
    snprintf(resources, sizeof resources, "%s/", argv[2]);
    int cycles = atoi(argv[4]), steps = atoi(argv[5]);
    fmi3ValueReference vr[HOST_ARGS_MAX];
    int n_vr = host_args(argc - 6, argv + 6, set_vr, set_value, &n_set, vr);
    for (int i = 0; i < cycles; i++) {
        int rc = cycle(argv[1], resources, argv[3], steps, n_vr, vr);
        if (rc != 0) return rc;
    }
    return 0;
}
