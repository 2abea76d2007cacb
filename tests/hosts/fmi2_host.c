/* fmi2_host: a minimal FMI 2.0 co-simulation importer, the way a third-party tool uses an FMU.
 *
 *   fmi2_host LIBRARY RESOURCES_DIR GUID CYCLES STEPS [VR=VALUE ...] [VR ...]
 *
 * Each cycle: dlopen LIBRARY, fmi2Instantiate (resource location: RESOURCES_DIR as a
 * percent-encoded file URI),
 * enter initialization, set the Reals VR=VALUE, exit initialization, STEPS x fmi2DoStep (h = 0.05 s), print the Reals VR ... as
 * "t=<time> vr<VR>=<value> ...", fmi2Terminate, fmi2FreeInstance, dlclose. Then exit(0).
 * CYCLES "order": one cycle that also calls fmi2DoStep right after fmi2Instantiate and after
 * fmi2Terminate, printing "DoStep before initialization: <status>" and "DoStep after Terminate: <status>".
 * CYCLES "reset": one instance run three times, with fmi2Reset after each fmi2Terminate: with the
 * Reals VR=VALUE set, then without them, then with them again (three "t=..." lines).
 * Messages of the FMU's logger go to stderr as "[status category] message" (and a line "the logger
 * was called with the GIL held" if it was).
 * Exit status: 0 on success, 2 for bad arguments or a library that does not load, 3 when
 * fmi2Instantiate returns NULL, 4 when an FMI function returns fmi2Error or worse.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "file_uri.h"
#include "host_args.h"

static const char *status_name(fmi2Status s) {
    switch (s) {
    case fmi2OK: return "ok";
    case fmi2Warning: return "warning";
    case fmi2Discard: return "discard";
    case fmi2Error: return "error";
    case fmi2Fatal: return "fatal";
    default: return "pending";
    }
}

/* 1 if the calling thread holds the GIL of a Python in the process (an FMU that calls the
 * logger from inside Python can deadlock a host whose logger waits for another thread) */
static int gil_held(void) {
    int (*check)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Check");
    return check && check();
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    if (gil_held()) fprintf(stderr, "fmi2_host: the logger was called with the GIL held\n");
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %s] %s: ", status_name(status), category ? category : "", instance ? instance : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(name)                                                                      \
    fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name);              \
    if (!name) { fprintf(stderr, "fmi2_host: fmi2" #name " not found\n"); return 2; }

#define CHECK(call)                                                                     \
    do { fmi2Status s_ = (call);                                                        \
         if (s_ > fmi2Warning) { fprintf(stderr, "fmi2_host: %s returned %s\n", #call, status_name(s_)); \
                                 return 4; } } while (0)

static fmi2ValueReference set_vr[HOST_ARGS_MAX];
static double set_value[HOST_ARGS_MAX];
static int n_set = 0;

static int order_check = 0; /* CYCLES "order": also fmi2DoStep before initialization and after fmi2Terminate */
static int reset_check = 0; /* CYCLES "reset": three runs of one instance, fmi2Reset in between */

#define RUN_FUNCTIONS fmi2SetupExperimentTYPE *SetupExperiment, fmi2EnterInitializationModeTYPE *EnterInitializationMode, \
    fmi2ExitInitializationModeTYPE *ExitInitializationMode, fmi2DoStepTYPE *DoStep, fmi2GetRealTYPE *GetReal, \
    fmi2SetRealTYPE *SetReal

/* initialization (with the sets if with_sets), STEPS steps, the printed Reals */
static int run(fmi2Component c, RUN_FUNCTIONS, int steps, int with_sets, int n_vr, const fmi2ValueReference *vr) {
    const double h = 0.05;
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(EnterInitializationMode(c));
    if (with_sets && n_set > 0) CHECK(SetReal(c, set_vr, (size_t)n_set, set_value));
    CHECK(ExitInitializationMode(c));
    for (int k = 0; k < steps; k++) CHECK(DoStep(c, k * h, h, fmi2True));
    if (n_vr > 0) {
        double values[64];
        CHECK(GetReal(c, vr, (size_t)n_vr, values));
        printf("t=%.17g", steps * h);
        for (int i = 0; i < n_vr; i++) printf(" vr%u=%.17g", vr[i], values[i]);
        printf("\n");
        fflush(stdout);
    }
    return 0;
}

static int cycle(const char *library, const char *uri, const char *guid, int steps,
                 int n_vr, const fmi2ValueReference *vr) {
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "fmi2_host: %s\n", dlerror()); return 2; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(DoStep) LOAD(GetReal) LOAD(SetReal) LOAD(Terminate) LOAD(FreeInstance) LOAD(Reset)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("instance", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2_host: fmi2Instantiate returned NULL\n"); dlclose(lib); return 3; }
    const double h = 0.05, t = steps * h;
    if (order_check) printf("DoStep before initialization: %s\n", status_name(DoStep(c, 0.0, h, fmi2True)));
    int rc = run(c, SetupExperiment, EnterInitializationMode, ExitInitializationMode, DoStep, GetReal, SetReal,
                 steps, 1, n_vr, vr);
    if (rc != 0) return rc;
    CHECK(Terminate(c));
    for (int again = 0; reset_check && again < 2; again++) {
        CHECK(Reset(c));
        rc = run(c, SetupExperiment, EnterInitializationMode, ExitInitializationMode, DoStep, GetReal, SetReal,
                 steps, again == 1, n_vr, vr);
        if (rc != 0) return rc;
        CHECK(Terminate(c));
    }
    if (order_check) printf("DoStep after Terminate: %s\n", status_name(DoStep(c, t, h, fmi2True)));
    FreeInstance(c);
    if (dlclose(lib) != 0) { fprintf(stderr, "fmi2_host: dlclose: %s\n", dlerror()); return 2; }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s LIBRARY RESOURCES_DIR GUID CYCLES STEPS [VR=VALUE ...] [VR ...]\n", argv[0]);
        return 2;
    }
    char uri[4096];
    file_uri(argv[2], uri, sizeof uri);
    order_check = strcmp(argv[4], "order") == 0;
    reset_check = strcmp(argv[4], "reset") == 0;
    int cycles = order_check || reset_check ? 1 : atoi(argv[4]), steps = atoi(argv[5]);
    fmi2ValueReference vr[HOST_ARGS_MAX];
    int n_vr = host_args(argc - 6, argv + 6, set_vr, set_value, &n_set, vr);
    for (int i = 0; i < cycles; i++) {
        int rc = cycle(argv[1], uri, argv[3], steps, n_vr, vr);
        if (rc != 0) return rc;
    }
    return 0;
}
