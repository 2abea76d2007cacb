/* fmi_call_cost: nanoseconds per FMI 2.0 call of one co-simulation FMU, timed in C.
 *
 *   fmi_call_cost LIBRARY RESOURCES_DIR GUID N IN_VR OUT_VR...      (a program: a C host)
 *   measure(argc, argv, result)   (-DAS_LIBRARY: called from Python with the GIL held, as
 *                                  the project's compiled master loop calls FMUs)
 *
 * Instantiates and initializes the FMU, then times N calls of each of: fmi2SetReal of the
 * input IN_VR, fmi2GetReal of the outputs OUT_VR..., fmi2DoStep (h = 0.05 s), and the three
 * in turn (one communication step of a master): "set get step cycle" in ns per call.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String i, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)i; (void)s; (void)c;
    fprintf(stderr, "%s\n", m);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e9 + ts.tv_nsec;
}

int measure(int argc, char **argv, double result[4]) {
    if (argc < 7) { fprintf(stderr, "usage: %s LIBRARY RESOURCES GUID N IN_VR OUT_VR...\n", argv[0]); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    fmi2InstantiateTYPE *Instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *Setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *Enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *Exit = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *SetReal = (fmi2SetRealTYPE *)dlsym(lib, "fmi2SetReal");
    fmi2GetRealTYPE *GetReal = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    fmi2DoStepTYPE *DoStep = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    char uri[4096];
    snprintf(uri, sizeof uri, "file://%s", argv[2]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("bench", fmi2CoSimulation, argv[3], uri, &cb, fmi2False, fmi2False);
    if (!c) return 3;
    Setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    Enter(c);
    Exit(c);
    long n = atol(argv[4]);
    fmi2ValueReference in = (fmi2ValueReference)atoi(argv[5]), out[16];
    int n_out = argc - 6 > 16 ? 16 : argc - 6;
    for (int i = 0; i < n_out; i++) out[i] = (fmi2ValueReference)atoi(argv[6 + i]);
    double values[16], u = 0.0, t = 0.0, h = 0.05, t0;
    int bad = 0;
    t0 = now();
    for (long k = 0; k < n; k++) { u = 1e-3 * (double)(k & 7); bad |= SetReal(c, &in, 1, &u); }
    double set = (now() - t0) / n;
    t0 = now();
    for (long k = 0; k < n; k++) bad |= GetReal(c, out, (size_t)n_out, values);
    double get = (now() - t0) / n;
    t0 = now();
    for (long k = 0; k < n; k++, t += h) bad |= DoStep(c, t, h, fmi2True);
    double step = (now() - t0) / n;
    t0 = now();
    for (long k = 0; k < n; k++, t += h) {
        u = 1e-3 * (double)(k & 7);
        bad |= SetReal(c, &in, 1, &u);
        bad |= DoStep(c, t, h, fmi2True);
        bad |= GetReal(c, out, (size_t)n_out, values);
    }
    double cycle = (now() - t0) / n;
    result[0] = set;
    result[1] = get;
    result[2] = step;
    result[3] = cycle;
    return bad ? 4 : 0;
}

#ifndef AS_LIBRARY
int main(int argc, char **argv) {
    double result[4];
    int status = measure(argc, argv, result);
    if (status == 0) printf("%.1f %.1f %.1f %.1f\n", result[0], result[1], result[2], result[3]);
    return status;
}
#endif
