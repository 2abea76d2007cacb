/* fmi2_threads_host: two FMI 2.0 co-simulation FMUs instantiated at the same moment by two
 * threads of a host without Python (a parallel master does that).
 *
 *   fmi2_threads_host LIBRARY1 RESOURCES_DIR1 GUID1 LIBRARY2 RESOURCES_DIR2 GUID2
 *
 * Both libraries are loaded first; then each thread waits at a barrier, instantiates its FMU
 * (resource location: the folder as a percent-encoded file URI), initializes it, does 20
 * steps of 0.05 s, reads value reference 0, terminates and frees it. The two libraries may
 * be the same file (one FMU, two instances). Messages of the FMUs' loggers go to stderr.
 * Exit status: 0 when both threads succeeded, 2 for bad arguments or a library that does not
 * load, 3 when an instantiation returned NULL, 4 when an FMI function returned an error.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "file_uri.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    flockfile(stderr); /* one line per message: the two threads log at once */
    fprintf(stderr, "[%d %s] %s: ", (int)status, category ? category : "", instance ? instance : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    funlockfile(stderr);
    va_end(args);
}

typedef struct {
    void *lib;
    char uri[4096];
    const char *guid;
    char name[16];
    int rc;
} Job;

static pthread_barrier_t barrier;
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

#define F(lib, name) ((fmi2##name##TYPE *)dlsym(lib, "fmi2" #name))

static void *work(void *arg) {
    Job *j = arg;
    pthread_barrier_wait(&barrier);
    fmi2Component c = F(j->lib, Instantiate)(j->name, fmi2CoSimulation, j->guid, j->uri, &callbacks, fmi2False,
                                             fmi2False);
    if (!c) { fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", j->name); j->rc = 3; return NULL; }
    int bad = F(j->lib, SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning;
    bad |= F(j->lib, EnterInitializationMode)(c) > fmi2Warning;
    bad |= F(j->lib, ExitInitializationMode)(c) > fmi2Warning;
    for (int k = 0; k < 20 && !bad; k++) bad |= F(j->lib, DoStep)(c, k * 0.05, 0.05, fmi2True) > fmi2Warning;
    fmi2ValueReference vr[1] = {0};
    double value[1];
    bad |= F(j->lib, GetReal)(c, vr, 1, value) > fmi2Warning;
    bad |= F(j->lib, Terminate)(c) > fmi2Warning;
    F(j->lib, FreeInstance)(c);
    if (!bad) printf("%s vr0=%.17g\n", j->name, value[0]);
    j->rc = bad ? 4 : 0;
    return NULL;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s LIBRARY1 RESOURCES_DIR1 GUID1 LIBRARY2 RESOURCES_DIR2 GUID2\n", argv[0]);
        return 2;
    }
    Job jobs[2];
    for (int i = 0; i < 2; i++) {
        jobs[i].lib = dlopen(argv[1 + 3 * i], RTLD_NOW | RTLD_LOCAL);
        if (!jobs[i].lib) { fprintf(stderr, "fmi2_threads_host: %s\n", dlerror()); return 2; }
        file_uri(argv[2 + 3 * i], jobs[i].uri, sizeof jobs[i].uri);
        jobs[i].guid = argv[3 + 3 * i];
        snprintf(jobs[i].name, sizeof jobs[i].name, "thread%d", i);
        jobs[i].rc = 0;
    }
    pthread_barrier_init(&barrier, NULL, 2);
    pthread_t threads[2];
    for (int i = 0; i < 2; i++) pthread_create(&threads[i], NULL, work, &jobs[i]);
    for (int i = 0; i < 2; i++) pthread_join(threads[i], NULL);
    fflush(stdout);
    return jobs[0].rc ? jobs[0].rc : jobs[1].rc;
}
