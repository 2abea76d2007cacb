/* fmu_layer.c: the native FMI layer of the project's Python FMUs (FMI 2.0 and FMI 3.0
 * co-simulation), in place of pythonfmu's and pythonfmu3's binaries.
 *
 * Compiled by cosim/build/native_layer.py with -DAUV_FMI_VERSION=2 or 3 against the FMI headers
 * and the headers of the Python the FMU is built with, it serves any FMU whose slave class
 * derives from pythonfmu's Fmi2Slave or pythonfmu3's Fmi3SlaveBase. What it guarantees to
 * the host, whatever the host is:
 *
 *  - Python: if the process already runs an initialized interpreter, it is used. Otherwise
 *    the libpython recorded by the builder in resources/auv_cosim_python.txt (or the one
 *    named by the environment variable AUV_COSIM_LIBPYTHON) is loaded with RTLD_GLOBAL and
 *    initialized with an isolated configuration (no PYTHONHOME, PYTHONPATH, user site, nor
 *    signal handlers of the host's environment), its prefix found from the recorded
 *    executable or from the library's own location; then the GIL is released. The
 *    interpreter is never finalized: not when an instance is freed, not when the library is
 *    unloaded (it is linked with -z nodelete, so dlclose never unmaps code that Python
 *    objects still reference), not at exit.
 *  - Every C-API function is resolved with dlsym: the library has no undefined Python
 *    symbol, so a host that loads it with RTLD_NOW succeeds and gets a clear message if
 *    Python is missing. Every call takes the GIL with PyGILState_Ensure/Release.
 *  - Isolation: the FMU's own modules are imported by loader.py (compiled in as a string)
 *    into a table of the FMU's own; other FMUs and the host keep theirs. The loader and its
 *    table are one per process (keyed by the FMU's code digest), whichever copy of this
 *    library runs: an FMU reloaded from a fresh folder is not imported again.
 *  - Threads: the copies of this library (one per FMU) start Python once, under a lock on
 *    the libpython file; every import of an FMU's code runs under the loader's one lock.
 *  - Errors: a Python exception becomes fmi2Error/fmi3Error and one line naming the cause on
 *    the host's logger (the traceback too while debug logging is on), called once the GIL
 *    is released, the slave's text never as the logger's format; if Python or a module
 *    cannot be found, the instantiation returns NULL and the logger names what is missing,
 *    the interpreter found and the fix.
 */
#define _GNU_SOURCE 1 /* dladdr */
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* types and constants only: every function is called through `py` */

#include <ctype.h>
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#if AUV_FMI_VERSION == 2
#include "fmi2Functions.h"
#elif AUV_FMI_VERSION == 3
#include "fmi3Functions.h"
#else
#error "compile with -DAUV_FMI_VERSION=2 or -DAUV_FMI_VERSION=3"
#endif

#include "fmu_layer_loader.h" /* LOADER_SOURCE: fmu_src/native/loader.py as a C string */

#define LIBPYTHON_ENV "AUV_COSIM_LIBPYTHON"
#define PYTHON_FILE "auv_cosim_python.txt"
/* "malloc" or "malloc_debug": the allocator of a Python this layer starts (the isolated
 * configuration ignores PYTHONMALLOC; valgrind needs Python's blocks to be malloc's) */
#define PYTHONMALLOC_ENV "AUV_COSIM_PYTHONMALLOC"

/* ------------------------------------------------------------------ the Python C API */

static struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
    PyGILState_STATE (*GILState_Ensure)(void);
    void (*GILState_Release)(PyGILState_STATE);
    PyThreadState *(*Eval_SaveThread)(void);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*Unicode_FromString)(const char *);
    PyObject *(*Unicode_InternFromString)(const char *);
    const char *(*Unicode_AsUTF8)(PyObject *);
    PyObject *(*Float_FromDouble)(double);
    double (*Float_AsDouble)(PyObject *);
    PyObject *(*Long_FromUnsignedLong)(unsigned long);
    PyObject *(*Long_FromLongLong)(long long);
    PyObject *(*Long_FromUnsignedLongLong)(unsigned long long);
    long long (*Long_AsLongLong)(PyObject *);
    unsigned long long (*Long_AsUnsignedLongLong)(PyObject *);
    PyObject *(*Bool_FromLong)(long);
    int (*Object_IsTrue)(PyObject *);
    PyObject *(*Object_GetAttrString)(PyObject *, const char *);
    int (*Object_HasAttrString)(PyObject *, const char *);
    PyObject *(*Object_Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*Object_VectorcallMethod)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*Object_Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*List_New)(Py_ssize_t);
    int (*List_SetSlice)(PyObject *, Py_ssize_t, Py_ssize_t, PyObject *);
    PyObject *(*Sequence_Fast)(PyObject *, const char *);
    PyObject *(*Tuple_New)(Py_ssize_t);
    PyObject *(*Dict_New)(void);
    int (*Dict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*Dict_GetItemString)(PyObject *, const char *);
    PyObject *(*Eval_GetBuiltins)(void);
    PyObject *(*CompileString)(const char *, const char *, int);
    PyObject *(*Eval_EvalCode)(PyObject *, PyObject *, PyObject *);
    PyObject *(*Err_Occurred)(void);
    void (*Err_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*Err_NormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*Err_Clear)(void);
    int (*Exception_SetTraceback)(PyObject *, PyObject *);
    PyObject *(*Bytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*Bytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    void (*PreConfig_InitIsolatedConfig)(PyPreConfig *);
    PyStatus (*PreInitialize)(const PyPreConfig *);
    void (*Config_InitIsolatedConfig)(PyConfig *);
    PyStatus (*Config_SetBytesString)(PyConfig *, wchar_t **, const char *);
    PyStatus (*InitializeFromConfig)(const PyConfig *);
    void (*Config_Clear)(PyConfig *);
    int (*Status_Exception)(PyStatus);
    PyObject *None;
    PyTypeObject *Bool_Type;
} py;

/* the Python found (or the reason it was not), the loader's namespace, interned names */
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;
static int api_ready = 0;    /* Python found and running (set under python_lock) */
static int python_failed = 0; /* its initialization failed: python_problem says why, never tried again */
static int python_ready = 0; /* ... and the loader set up (set with the GIL held) */
static char python_problem[2048];
static char python_found[1100];
static PyObject *loader_load, *loader_describe, *loader_traceback;

enum { M_SETUP, M_ENTER, M_EXIT, M_STEP, M_TERMINATE, M_GET_STATE, M_SET_STATE, M_TO_BYTES, M_FROM_BYTES,
       M_GET_REAL, M_SET_REAL, M_GET_INT, M_SET_INT, M_GET_INT64, M_SET_INT64, M_GET_UINT64, M_SET_UINT64,
       M_GET_BOOL, M_SET_BOOL, M_GET_STRING, M_SET_STRING, M_RESET, M_COUNT };
static const char *const METHOD_NAMES[M_COUNT] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step", "terminate",
    "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
#if AUV_FMI_VERSION == 2
    "get_real", "set_real", "get_integer", "set_integer",
#else
    "get_float64", "set_float64", "get_int32", "set_int32",
#endif
    "get_int64", "set_int64", "get_uint64", "set_uint64",
    "get_boolean", "set_boolean", "get_string", "set_string",
    "reset_instance", /* optional: a slave that has it is reset in place (see reset()) */
};
static PyObject *method_name[M_COUNT];

static int read_text(const char *path, char *buffer, size_t size) {
    FILE *f = fopen(path, "rb");
    if (!f) return -1;
    size_t n = fread(buffer, 1, size - 1, f);
    buffer[n] = '\0';
    fclose(f);
    return 0;
}

/* the value of "key=value" in a text of lines, copied into out ("" if absent) */
static void text_value(const char *text, const char *key, char *out, size_t size) {
    size_t k = strlen(key);
    out[0] = '\0';
    for (const char *line = text; line && *line; line = strchr(line, '\n') ? strchr(line, '\n') + 1 : NULL) {
        if (strncmp(line, key, k) == 0 && line[k] == '=') {
            const char *v = line + k + 1, *end = strchr(v, '\n');
            size_t n = end ? (size_t)(end - v) : strlen(v);
            if (n >= size) n = size - 1;
            memcpy(out, v, n);
            out[n] = '\0';
            return;
        }
    }
}

static int is_file(const char *path) {
    struct stat st;
    return path[0] && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static void *symbol(void *handle, const char *name, int *missing) {
    void *p = dlsym(handle, name);
    if (!p && !*missing) {
        *missing = 1;
        snprintf(python_problem, sizeof python_problem, "the Python C-API function %s was not found (%s)", name,
                 python_found);
    }
    return p;
}

static int resolve_api(void *h) {
    int missing = 0;
#define R(field, name) *(void **)&py.field = symbol(h, name, &missing)
    R(IsInitialized, "Py_IsInitialized"); R(GetVersion, "Py_GetVersion");
    R(GILState_Ensure, "PyGILState_Ensure"); R(GILState_Release, "PyGILState_Release");
    R(Eval_SaveThread, "PyEval_SaveThread"); R(IncRef, "Py_IncRef"); R(DecRef, "Py_DecRef");
    R(Unicode_FromString, "PyUnicode_FromString"); R(Unicode_InternFromString, "PyUnicode_InternFromString");
    R(Unicode_AsUTF8, "PyUnicode_AsUTF8"); R(Float_FromDouble, "PyFloat_FromDouble");
    R(Float_AsDouble, "PyFloat_AsDouble"); R(Long_FromUnsignedLong, "PyLong_FromUnsignedLong");
    R(Long_FromLongLong, "PyLong_FromLongLong"); R(Long_FromUnsignedLongLong, "PyLong_FromUnsignedLongLong");
    R(Long_AsLongLong, "PyLong_AsLongLong"); R(Long_AsUnsignedLongLong, "PyLong_AsUnsignedLongLong");
    R(Bool_FromLong, "PyBool_FromLong"); R(Object_IsTrue, "PyObject_IsTrue");
    R(Object_GetAttrString, "PyObject_GetAttrString"); R(Object_HasAttrString, "PyObject_HasAttrString");
    R(Object_Call, "PyObject_Call"); R(Object_VectorcallMethod, "PyObject_VectorcallMethod");
    R(Object_Vectorcall, "PyObject_Vectorcall");
    R(List_New, "PyList_New"); R(List_SetSlice, "PyList_SetSlice"); R(Sequence_Fast, "PySequence_Fast");
    R(Tuple_New, "PyTuple_New"); R(Dict_New, "PyDict_New"); R(Dict_SetItemString, "PyDict_SetItemString");
    R(Dict_GetItemString, "PyDict_GetItemString"); R(Eval_GetBuiltins, "PyEval_GetBuiltins");
    R(CompileString, "Py_CompileString"); R(Eval_EvalCode, "PyEval_EvalCode");
    R(Err_Occurred, "PyErr_Occurred"); R(Err_Fetch, "PyErr_Fetch");
    R(Err_NormalizeException, "PyErr_NormalizeException"); R(Err_Clear, "PyErr_Clear");
    R(Exception_SetTraceback, "PyException_SetTraceback");
    R(Bytes_FromStringAndSize, "PyBytes_FromStringAndSize"); R(Bytes_AsStringAndSize, "PyBytes_AsStringAndSize");
    R(PreConfig_InitIsolatedConfig, "PyPreConfig_InitIsolatedConfig"); R(PreInitialize, "Py_PreInitialize");
    R(Config_InitIsolatedConfig, "PyConfig_InitIsolatedConfig"); R(Config_SetBytesString, "PyConfig_SetBytesString");
    R(InitializeFromConfig, "Py_InitializeFromConfig"); R(Config_Clear, "PyConfig_Clear");
    R(Status_Exception, "PyStatus_Exception"); R(None, "_Py_NoneStruct");
    R(Bool_Type, "PyBool_Type");
#undef R
    return missing ? -1 : 0;
}

/* The prefix of the library's installation: the nearest folder above it that holds
 * lib/python3.X/os.py ("/usr" for Debian's /usr/lib/x86_64-linux-gnu/libpython3.X.so.1.0,
 * "<prefix>" for "<prefix>/lib/libpython3.X.so.1.0"); the folder two levels up if none does
 * (then the initialization's error names what is missing). */
static void prefix_of_library(const char *library, char *out, size_t size) {
    char probe[1200];
    snprintf(out, size, "%s", library);
    for (char *slash = strrchr(out, '/'); slash; slash = strrchr(out, '/')) {
        *slash = '\0';
        snprintf(probe, sizeof probe, "%s/lib/python%d.%d/os.py", out, PY_MAJOR_VERSION, PY_MINOR_VERSION);
        if (is_file(probe)) {
            if (!out[0]) snprintf(out, size, "/");
            return;
        }
    }
    snprintf(out, size, "%s", library);
    for (int i = 0; i < 2; i++) {
        char *slash = strrchr(out, '/');
        if (!slash) { out[0] = '\0'; return; }
        *slash = '\0';
    }
}

static int initialize_python(const char *library, const char *executable) {
    const char *allocator = getenv(PYTHONMALLOC_ENV);
    if (allocator && allocator[0]) {
        PyPreConfig pre;
        py.PreConfig_InitIsolatedConfig(&pre);
        if (strcmp(allocator, "malloc") == 0) pre.allocator = PYMEM_ALLOCATOR_MALLOC;
        else if (strcmp(allocator, "malloc_debug") == 0) pre.allocator = PYMEM_ALLOCATOR_MALLOC_DEBUG;
        else {
            snprintf(python_problem, sizeof python_problem, "%s=%.100s: expected 'malloc' or 'malloc_debug' (or unset "
                     "for Python's own allocator)", PYTHONMALLOC_ENV, allocator);
            return -1;
        }
        PyStatus pre_status = py.PreInitialize(&pre);
        if (py.Status_Exception(pre_status)) {
            snprintf(python_problem, sizeof python_problem, "Python (%s) could not be pre-initialized: %s",
                     python_found, pre_status.err_msg ? pre_status.err_msg : "unknown error");
            return -1;
        }
    }
    PyConfig config;
    py.Config_InitIsolatedConfig(&config);
    PyStatus status;
    char home[1024];
    if (is_file(executable)) {
        /* the interpreter's own executable: its prefix, or its virtualenv's, is found from it */
        status = py.Config_SetBytesString(&config, &config.program_name, executable);
        if (!py.Status_Exception(status)) status = py.Config_SetBytesString(&config, &config.executable, executable);
    } else {
        prefix_of_library(library, home, sizeof home);
        status = py.Config_SetBytesString(&config, &config.home, home);
    }
    if (!py.Status_Exception(status)) status = py.InitializeFromConfig(&config);
    py.Config_Clear(&config);
    if (py.Status_Exception(status)) {
        snprintf(python_problem, sizeof python_problem, "Python (%s) could not be initialized: %s%s%s",
                 python_found, status.func ? status.func : "", status.func ? ": " : "",
                 status.err_msg ? status.err_msg : "unknown error");
        return -1;
    }
    py.Eval_SaveThread(); /* release the GIL: every FMI call takes it with PyGILState_Ensure */
    return 0;
}

static int compiled_version_matches(void) {
    char expected[16];
    snprintf(expected, sizeof expected, "%d.%d.", PY_MAJOR_VERSION, PY_MINOR_VERSION);
    return strncmp(py.GetVersion(), expected, strlen(expected)) == 0;
}

/* A lock shared by every copy of this layer in the process (each FMU's library is a copy of
 * its own, with its own statics): flock on a descriptor opened on the file that holds the
 * Python C API. Locks of two descriptors of one file exclude each other also within one
 * process, so two FMUs instantiated at once by two threads start Python once. -1 if the
 * file cannot be opened (then python_lock alone serializes this copy's threads). */
static int lock_python_file(void) {
    Dl_info info;
    if (!dladdr((void *)py.IsInitialized, &info) || !info.dli_fname || !info.dli_fname[0]) return -1;
    const char *file = info.dli_fname;
    int fd = open(file, O_RDONLY | O_CLOEXEC);
    if (fd < 0 && strchr(file, '/') == NULL) fd = open("/proc/self/exe", O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    while (flock(fd, LOCK_EX) != 0) {
        if (errno != EINTR) { close(fd); return -1; }
    }
    return fd;
}

static void unlock_python_file(int fd) {
    if (fd < 0) return;
    flock(fd, LOCK_UN);
    close(fd);
}

/* Find (and if needed start) Python under python_lock; 0 on success, else python_problem says why. */
static int locate_python(const char *resources) {
    pthread_mutex_lock(&python_lock);
    if (api_ready) { pthread_mutex_unlock(&python_lock); return 0; }
    if (python_failed) { pthread_mutex_unlock(&python_lock); return -1; } /* python_problem is kept */
    char text[4096] = "", library[1024], executable[1024], path[1200];
    snprintf(path, sizeof path, "%s/%s", resources, PYTHON_FILE);
    read_text(path, text, sizeof text);
    text_value(text, "library", library, sizeof library);
    text_value(text, "executable", executable, sizeof executable);
    const char *override = getenv(LIBPYTHON_ENV);
    if (override && override[0]) {
        snprintf(library, sizeof library, "%s", override);
        executable[0] = '\0'; /* the override's own prefix, from its location */
    }
    void *handle = NULL;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        handle = RTLD_DEFAULT; /* the process has Python (a Python program, or a host that links it) */
        snprintf(python_found, sizeof python_found, "the Python of the process");
    } else if (library[0] && (handle = dlopen(library, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD))) {
        snprintf(python_found, sizeof python_found, "%s, already loaded", library); /* by another library */
    } else if (library[0] && is_file(library)) {
        handle = dlopen(library, RTLD_NOW | RTLD_GLOBAL);
        if (!handle) {
            snprintf(python_problem, sizeof python_problem, "%s could not be loaded: %s", library, dlerror());
            goto fail;
        }
        snprintf(python_found, sizeof python_found, "%s", library);
    } else {
        snprintf(python_problem, sizeof python_problem,
                 "no Python found: the process has none and the libpython %s%s%s does not exist "
                 "(fix: install Python %d.%d built with --enable-shared there, or set %s to the full path of a "
                 "libpython%d.%d.so.1.0)",
                 library[0] ? library : "(not recorded)", override && override[0] ? " named by " : "",
                 override && override[0] ? LIBPYTHON_ENV : (library[0] ? " recorded in the FMU" : ""),
                 PY_MAJOR_VERSION, PY_MINOR_VERSION, LIBPYTHON_ENV, PY_MAJOR_VERSION, PY_MINOR_VERSION);
        goto fail;
    }
    /* the version first (Py_GetVersion is in every Python): an older Python lacks C-API
       functions this layer uses, and a missing one would hide the real cause */
    int missing = 0;
    *(void **)&py.GetVersion = symbol(handle, "Py_GetVersion", &missing);
    if (missing) goto fail;
    if (!compiled_version_matches()) {
        snprintf(python_problem, sizeof python_problem,
                 "this FMU was built for Python %d.%d, but %s is Python %.20s (fix: run it in Python %d.%d, or "
                 "rebuild it with that Python)", PY_MAJOR_VERSION, PY_MINOR_VERSION, python_found, py.GetVersion(),
                 PY_MAJOR_VERSION, PY_MINOR_VERSION);
        goto fail;
    }
    if (resolve_api(handle) != 0) goto fail;
    if (!py.IsInitialized()) {
        int fd = lock_python_file();
        int failed = !py.IsInitialized() && initialize_python(library, executable) != 0; /* checked again */
        unlock_python_file(fd);
        if (failed) { /* Py_InitializeFromConfig must not run twice in a process */
            python_failed = 1;
            goto fail;
        }
    }
    api_ready = 1;
    pthread_mutex_unlock(&python_lock);
    return 0;
fail:
    pthread_mutex_unlock(&python_lock);
    return -1;
}

/* Python ready for FMUs: found, running, and the loader set up (under the GIL, not under
 * python_lock: a thread that holds the GIL may wait for python_lock). */
static int ensure_python(const char *resources) {
    if (locate_python(resources) != 0) return -1;
    if (python_ready) return 0;
    PyGILState_STATE gil = py.GILState_Ensure();
    if (python_ready) { py.GILState_Release(gil); return 0; }
    PyObject *ns = py.Dict_New(), *code = NULL, *result = NULL;
    if (ns && py.Dict_SetItemString(ns, "__builtins__", py.Eval_GetBuiltins()) == 0 &&
        py.Dict_SetItemString(ns, "__name__", py.Unicode_InternFromString("auv_cosim_fmu_loader")) == 0)
        code = py.CompileString(LOADER_SOURCE, "fmu_src/native/loader.py", Py_file_input);
    if (code) result = py.Eval_EvalCode(code, ns, ns);
    /* the process's loader (sys._auv_cosim_fmu_loader_1): the first copy's, whichever this is */
    PyObject *shared = result ? py.Dict_GetItemString(ns, "SHARED") : NULL;
    if (shared && PyDict_Check(shared)) {
        loader_load = py.Dict_GetItemString(shared, "load");
        loader_describe = py.Dict_GetItemString(shared, "describe_exception");
        loader_traceback = py.Dict_GetItemString(shared, "format_traceback");
        if (loader_load) py.IncRef(loader_load);
        if (loader_describe) py.IncRef(loader_describe);
        if (loader_traceback) py.IncRef(loader_traceback);
        for (int i = 0; i < M_COUNT; i++) method_name[i] = py.Unicode_InternFromString(METHOD_NAMES[i]);
    }
    /* loader_* and method_name stay referenced for the life of the process; this copy's
     * namespace only while its functions are the shared ones */
    if (ns) py.DecRef(ns);
    if (code) py.DecRef(code);
    if (result) py.DecRef(result);
    int ok = result && loader_load && loader_describe && loader_traceback;
    if (!ok) {
        py.Err_Clear();
        snprintf(python_problem, sizeof python_problem, "the FMU loader could not be set up in %s", python_found);
    }
    if (ok) python_ready = 1;
    py.GILState_Release(gil);
    return ok ? 0 : -1;
}

/* ------------------------------------------------------------------------- instances */

typedef struct {
    char *name;
    char *resources;        /* folder, without a trailing '/' */
    PyObject *cls;          /* the slave class */
    PyObject *slave;        /* the slave instance */
    PyObject *log_queue;    /* slave.log_queue, drained after each call */
    PyObject *strings;      /* the strings of the last get_string, alive until the next */
    PyObject *vr_list[2];   /* the last value-reference lists of a get and a set, reused when equal */
    unsigned int *vr_copy[2];
    size_t vr_n[2];
    int logging_on;
    int visible;
    int stepping;           /* 0 before ExitInitializationMode, 1 after (doStep allowed), -1 after Terminate */
    struct Pending *pending; /* messages logged while the GIL was held, sent after its release */
    struct Pending **pending_tail;
#if AUV_FMI_VERSION == 2
    fmi2CallbackFunctions callbacks;
#else
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
#endif
} Instance;

#if AUV_FMI_VERSION == 2
typedef fmi2Status Status;
#define S_OK fmi2OK
#define S_WARNING fmi2Warning
#define S_DISCARD fmi2Discard
#define S_ERROR fmi2Error
#define S_FATAL fmi2Fatal
#else
typedef fmi3Status Status;
#define S_OK fmi3OK
#define S_WARNING fmi3Warning
#define S_DISCARD fmi3Discard
#define S_ERROR fmi3Error
#define S_FATAL fmi3Fatal
#endif

/* A message logged while this thread held the GIL: the host's logger is called after the GIL
 * is released (a logger that waits for another thread of the host, which waits for the GIL in
 * an FMI call, would otherwise deadlock the process). */
typedef struct Pending {
    struct Pending *next;
    Status status;
    char *category;
    char *message;
} Pending;

static _Thread_local int gil_held = 0; /* > 0 while this thread holds the GIL taken by this layer */

/* call the host's logger (plain text, never a format) */
static void deliver(const Instance *inst, Status status, const char *category, const char *message) {
#if AUV_FMI_VERSION == 2
    if (inst && inst->callbacks.logger)
        inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name, status, category, "%s", message);
#else
    if (inst && inst->log_message) inst->log_message(inst->environment, status, category, message);
#endif
}

static char *copy_text(const char *s) {
    size_t n = strlen(s ? s : "") + 1;
    char *out = malloc(n);
    if (out) memcpy(out, s ? s : "", n);
    return out;
}

/* send one message to the host's logger now, or queue it while the GIL is held */
static void emit(Instance *inst, Status status, const char *category, const char *message) {
    if (!inst) return;
    if (gil_held > 0) {
        Pending *m = malloc(sizeof *m);
        if (m && (m->category = copy_text(category)) && (m->message = copy_text(message))) {
            m->next = NULL;
            m->status = status;
            if (!inst->pending_tail) inst->pending_tail = &inst->pending;
            *inst->pending_tail = m;
            inst->pending_tail = &m->next;
            return;
        }
        if (m) { free(m->category); free(m); }
    }
    deliver(inst, status, category, message);
}

/* send the queued messages (GIL released) */
static void flush_log(Instance *inst) {
    if (!inst) return;
    while (inst->pending) {
        Pending *m = inst->pending;
        inst->pending = m->next;
        deliver(inst, m->status, m->category, m->message);
        free(m->category);
        free(m->message);
        free(m);
    }
    inst->pending_tail = &inst->pending;
}

static PyGILState_STATE take_gil(void) {
    PyGILState_STATE state = py.GILState_Ensure();
    gil_held++;
    return state;
}

static void release_gil(PyGILState_STATE state) {
    gil_held--;
    py.GILState_Release(state);
}

static void emitf(Instance *inst, Status status, const char *category, const char *format, ...) {
    char message[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    emit(inst, status, category, message);
}

static const char *category_of(Status status) {
    switch (status) {
    case S_OK: return "logAll";
    case S_WARNING: return "logStatusWarning";
    case S_DISCARD: return "logStatusDiscard";
    case S_ERROR: return "logStatusError";
    default: return "logStatusFatal";
    }
}

/* forward the slave's queued LogMsg objects to the host (GIL held) */
static void drain_log(Instance *inst) {
    PyObject *q = inst->log_queue;
    if (!q || !PyList_Check(q) || PyList_GET_SIZE(q) == 0) return;
    Py_ssize_t n = PyList_GET_SIZE(q);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyList_GET_ITEM(q, i);
        PyObject *st = py.Object_GetAttrString(item, "status");
        PyObject *cat = py.Object_GetAttrString(item, "category");
        PyObject *msg = py.Object_GetAttrString(item, "msg");
        long long code = st ? py.Long_AsLongLong(st) : S_ERROR;
        if (py.Err_Occurred()) { py.Err_Clear(); code = S_ERROR; }
        const char *category = cat && cat != py.None ? py.Unicode_AsUTF8(cat) : NULL;
        if (!category) { py.Err_Clear(); category = category_of((Status)code); }
        const char *text = msg ? py.Unicode_AsUTF8(msg) : NULL;
        if (!text) { py.Err_Clear(); text = "(a log message that is not text)"; }
        if (code > S_OK || inst->logging_on) {
#if AUV_FMI_VERSION == 2
            /* pythonfmu's convention: the text is a printf format without arguments, a '%'
             * written '%%'. It is never given to the host's logger as its format (a '%s' or
             * '%n' in it would crash the host): '%%' becomes '%', any other '%' stays as it is,
             * and the text goes as the argument of "%s". */
            char *plain = malloc(strlen(text) + 1);
            if (plain) {
                char *o = plain;
                for (const char *c = text; *c; c++) {
                    *o++ = *c;
                    if (c[0] == '%' && c[1] == '%') c++;
                }
                *o = '\0';
            }
            emit(inst, (Status)code, category, plain ? plain : text);
            free(plain);
#else
            emit(inst, (Status)code, category, text);
#endif
        }
        if (st) py.DecRef(st);
        if (cat) py.DecRef(cat);
        if (msg) py.DecRef(msg);
    }
    py.List_SetSlice(q, 0, n, NULL);
}

/* Report the pending Python exception (GIL held) with status `level`: one line "<what> failed:
 * <cause>", the traceback too while debug logging is on; the exception is cleared. `what` names
 * the FMI function. Returns S_ERROR. */
static Status report_exception_as(Instance *inst, const char *what, Status level) {
    const char *category = level == S_WARNING ? "logStatusWarning" : "logStatusError";
    PyObject *type, *value, *tb;
    py.Err_Fetch(&type, &value, &tb);
    py.Err_NormalizeException(&type, &value, &tb);
    if (value && tb) py.Exception_SetTraceback(value, tb);
    drain_log(inst);
    const char *line = NULL;
    PyObject *args[1] = {value ? value : py.None};
    PyObject *described = value ? py.Object_Vectorcall(loader_describe, args, 1, NULL) : NULL;
    if (described) line = py.Unicode_AsUTF8(described);
    if (!line) { py.Err_Clear(); line = "an exception that could not be described"; }
    emitf(inst, level, category, "%s failed: %s", what, line);
    if (inst->logging_on && value) {
        PyObject *text = py.Object_Vectorcall(loader_traceback, args, 1, NULL);
        const char *t = text ? py.Unicode_AsUTF8(text) : NULL;
        if (t) emit(inst, level, category, t);
        else py.Err_Clear();
        if (text) py.DecRef(text);
    }
    if (described) py.DecRef(described);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
    return S_ERROR;
}

static Status report_exception(Instance *inst, const char *what) {
    return report_exception_as(inst, what, S_ERROR);
}

/* Call slave.<method>(args...) (GIL held); NULL after reporting an exception. */
static PyObject *call(Instance *inst, int method, const char *what, PyObject *const *args, size_t n) {
    PyObject *full[4];
    full[0] = inst->slave;
    for (size_t i = 0; i < n; i++) full[i + 1] = args[i];
    PyObject *result = py.Object_VectorcallMethod(method_name[method], full, n + 1, NULL);
    if (!result) report_exception(inst, what);
    else drain_log(inst);
    return result;
}

/* Call a method that returns nothing of interest; its status. */
static Status call_status(Instance *inst, int method, const char *what, PyObject *const *args, size_t n) {
    PyObject *result = call(inst, method, what, args, n);
    if (!result) return S_ERROR;
    py.DecRef(result);
    return S_OK;
}

#define ENTER(inst)                                                                        \
    if (!(inst)) return S_ERROR;                                                           \
    Instance *inst_ = (inst);                                                              \
    PyGILState_STATE gil_ = take_gil()
#define LEAVE(value) do { Status r_ = (value); release_gil(gil_); flush_log(inst_); return r_; } while (0)


/* the build digest of the FMU (resources/auv_cosim_python.txt), "" for FMUs without it */
static void build_digest(const char *resources, char *out, size_t size) {
    char text[4096] = "", path[1200];
    snprintf(path, sizeof path, "%s/%s", resources, PYTHON_FILE);
    read_text(path, text, sizeof text);
    text_value(text, "digest", out, size);
}

static PyObject *new_slave(Instance *inst) {
    PyObject *kwargs = py.Dict_New(), *args = py.Tuple_New(0), *slave = NULL;
    PyObject *name = py.Unicode_FromString(inst->name), *res = py.Unicode_FromString(inst->resources);
    PyObject *visible = py.Bool_FromLong(inst->visible);
    if (kwargs && args && name && res && visible && py.Dict_SetItemString(kwargs, "instance_name", name) == 0 &&
        py.Dict_SetItemString(kwargs, "resources", res) == 0 && py.Dict_SetItemString(kwargs, "visible", visible) == 0)
        slave = py.Object_Call(inst->cls, args, kwargs);
    if (kwargs) py.DecRef(kwargs);
    if (args) py.DecRef(args);
    if (name) py.DecRef(name);
    if (res) py.DecRef(res);
    if (visible) py.DecRef(visible);
    return slave;
}

static void set_slave(Instance *inst, PyObject *slave) {
    if (inst->log_queue) py.DecRef(inst->log_queue);
    if (inst->slave) py.DecRef(inst->slave);
    inst->slave = slave;
    inst->log_queue = py.Object_GetAttrString(slave, "log_queue");
    if (!inst->log_queue) py.Err_Clear();
}

static void free_instance(Instance *inst) {
    if (!inst) return;
    if (python_ready && (inst->slave || inst->cls || inst->strings || inst->vr_list[0] || inst->vr_list[1])) {
        PyGILState_STATE gil = py.GILState_Ensure();
        if (inst->log_queue) py.DecRef(inst->log_queue);
        if (inst->slave) py.DecRef(inst->slave);
        if (inst->cls) py.DecRef(inst->cls);
        if (inst->strings) py.DecRef(inst->strings);
        for (int i = 0; i < 2; i++) if (inst->vr_list[i]) py.DecRef(inst->vr_list[i]);
        py.GILState_Release(gil);
    }
    flush_log(inst);
    for (int i = 0; i < 2; i++) free(inst->vr_copy[i]);
    free(inst->name);
    free(inst->resources);
    free(inst);
}

/* Create the slave of a new instance; NULL (after logging why) on failure. */
static Instance *instantiate(Instance *inst, const char *fmi_function) {
    if (!inst->name || !inst->resources) {
        emitf(inst, S_FATAL, "logStatusFatal", "%s: out of memory", fmi_function);
        free_instance(inst);
        return NULL;
    }
    char record[1200];
    snprintf(record, sizeof record, "%s/%s", inst->resources, PYTHON_FILE);
    FILE *f = fopen(record, "rb"); /* every FMU with this layer has it */
    if (!f) {
        emitf(inst, S_FATAL, "logStatusFatal", "%s: cannot read %s: %s (is the resource location right?)",
              fmi_function, record, strerror(errno));
        free_instance(inst);
        return NULL;
    }
    fclose(f);
    if (ensure_python(inst->resources) != 0) {
        emitf(inst, S_FATAL, "logStatusFatal", "%s: %s", fmi_function, python_problem);
        free_instance(inst);
        return NULL;
    }
    char digest[128];
    build_digest(inst->resources, digest, sizeof digest);
    PyGILState_STATE gil = take_gil();
    PyObject *args[3] = {py.Unicode_FromString(inst->resources), py.Unicode_FromString(digest),
                         py.Long_FromLongLong(AUV_FMI_VERSION)};
    if (args[0] && args[1] && args[2]) inst->cls = py.Object_Vectorcall(loader_load, args, 3, NULL);
    for (int i = 0; i < 3; i++) if (args[i]) py.DecRef(args[i]);
    PyObject *slave = NULL;
    if (!inst->cls) {
        char what[1400];
        snprintf(what, sizeof what, "%s: importing the FMU's Python code from %s into %s", fmi_function,
                 inst->resources, python_found);
        report_exception(inst, what);
    } else if (!(slave = new_slave(inst))) {
        report_exception(inst, "creating the slave");
    } else {
        set_slave(inst, slave);
        drain_log(inst);
    }
    release_gil(gil);
    flush_log(inst);
    if (!slave) { free_instance(inst); return NULL; }
    return inst;
}

/* "file:///a/b%20c/" or "file:/a/b" -> "/a/b c"; a plain path stays as it is (no trailing '/') */
static char *path_of_uri(const char *uri) {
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

/* the Python list of value references, reused while the host asks for the same ones (GIL held) */
static PyObject *vr_list(Instance *inst, int which, const unsigned int *vr, size_t n) {
    if (inst->vr_list[which] && inst->vr_n[which] == n && memcmp(inst->vr_copy[which], vr, n * sizeof *vr) == 0) {
        py.IncRef(inst->vr_list[which]);
        return inst->vr_list[which];
    }
    PyObject *list = py.List_New((Py_ssize_t)n);
    if (!list) return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject *v = py.Long_FromUnsignedLong(vr[i]);
        if (!v) { py.DecRef(list); return NULL; }
        PyList_SET_ITEM(list, (Py_ssize_t)i, v);
    }
    unsigned int *copy = malloc(n ? n * sizeof *vr : 1);
    if (copy) {
        memcpy(copy, vr, n * sizeof *vr);
        if (inst->vr_list[which]) py.DecRef(inst->vr_list[which]);
        free(inst->vr_copy[which]);
        inst->vr_list[which] = list;
        inst->vr_copy[which] = copy;
        inst->vr_n[which] = n;
        py.IncRef(list);
    }
    return list;
}

enum { T_REAL, T_INT32, T_INT64, T_UINT64, T_BOOL, T_STRING };

/* get: slave.<method>(vrs) -> a sequence converted into `out` (elements of `type`) */
static Status get_values(Instance *inst, int method, const char *what, const unsigned int *vr, size_t n, void *out,
                         int type) {
    if (n == 0) return S_OK;
    PyObject *vrs = vr_list(inst, 0, vr, n);
    if (!vrs) return report_exception(inst, what);
    PyObject *result = call(inst, method, what, &vrs, 1);
    py.DecRef(vrs);
    if (!result) return S_ERROR;
    PyObject *seq = py.Sequence_Fast(result, "the getter did not return a sequence");
    py.DecRef(result);
    if (!seq) return report_exception(inst, what);
    if ((size_t)PySequence_Fast_GET_SIZE(seq) != n) {
        py.DecRef(seq);
        emitf(inst, S_ERROR, "logStatusError", "%s: the slave returned %zd values for %zu value references", what,
              PySequence_Fast_GET_SIZE(seq), n);
        return S_ERROR;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (size_t i = 0; i < n; i++) {
        PyObject *x = items[i];
        switch (type) {
        case T_REAL: ((double *)out)[i] = py.Float_AsDouble(x); break;
        case T_INT32: ((int *)out)[i] = (int)py.Long_AsLongLong(x); break;
        case T_INT64: ((long long *)out)[i] = py.Long_AsLongLong(x); break;
        case T_UINT64: ((unsigned long long *)out)[i] = py.Long_AsUnsignedLongLong(x); break;
#if AUV_FMI_VERSION == 2
        case T_BOOL: ((fmi2Boolean *)out)[i] = py.Object_IsTrue(x) > 0 ? fmi2True : fmi2False; break;
#else
        case T_BOOL: ((fmi3Boolean *)out)[i] = py.Object_IsTrue(x) > 0; break;
#endif
        case T_STRING: ((const char **)out)[i] = py.Unicode_AsUTF8(x); break;
        }
    }
    if (py.Err_Occurred()) { py.DecRef(seq); return report_exception(inst, what); }
    if (type == T_STRING) { /* the strings stay valid until the next get of strings */
        if (inst->strings) py.DecRef(inst->strings);
        inst->strings = seq;
    } else {
        py.DecRef(seq);
    }
    return S_OK;
}

/* set: slave.<method>(vrs, values) with `values` converted from `in` */
static Status set_values(Instance *inst, int method, const char *what, const unsigned int *vr, size_t n,
                         const void *in, int type) {
    if (n == 0) return S_OK;
    PyObject *values = py.List_New((Py_ssize_t)n);
    if (!values) return report_exception(inst, what);
    for (size_t i = 0; i < n; i++) {
        PyObject *x = NULL;
        switch (type) {
        case T_REAL: x = py.Float_FromDouble(((const double *)in)[i]); break;
        case T_INT32: x = py.Long_FromLongLong(((const int *)in)[i]); break;
        case T_INT64: x = py.Long_FromLongLong(((const long long *)in)[i]); break;
        case T_UINT64: x = py.Long_FromUnsignedLongLong(((const unsigned long long *)in)[i]); break;
#if AUV_FMI_VERSION == 2
        case T_BOOL: x = py.Bool_FromLong(((const fmi2Boolean *)in)[i] != fmi2False); break;
#else
        case T_BOOL: x = py.Bool_FromLong(((const fmi3Boolean *)in)[i]); break;
#endif
        case T_STRING: x = py.Unicode_FromString(((const char *const *)in)[i] ? ((const char *const *)in)[i] : ""); break;
        }
        if (!x) { py.DecRef(values); return report_exception(inst, what); }
        PyList_SET_ITEM(values, (Py_ssize_t)i, x);
    }
    PyObject *vrs = vr_list(inst, 1, vr, n);
    if (!vrs) { py.DecRef(values); return report_exception(inst, what); }
    PyObject *args[2] = {vrs, values};
    Status status = call_status(inst, method, what, args, 2);
    py.DecRef(vrs);
    py.DecRef(values);
    return status;
}

static Status do_step(Instance *inst, double t, double h, int *event, int *terminate, int *early) {
    if (inst->stepping != 1) {
        emitf(inst, S_ERROR, "logStatusError", "fmi%dDoStep(t=%g) called %s (the FMI order: instantiate, enter "
              "and exit initialization mode, then do steps)", AUV_FMI_VERSION, t,
              inst->stepping < 0 ? "after Terminate" : "before ExitInitializationMode");
        return S_ERROR;
    }
    PyObject *args[2] = {py.Float_FromDouble(t), py.Float_FromDouble(h)};
    PyObject *result = args[0] && args[1] ? call(inst, M_STEP, "do_step", args, 2) : NULL;
    if (args[0]) py.DecRef(args[0]);
    if (args[1]) py.DecRef(args[1]);
    if (!result) return S_ERROR;
    Status status;
    if (Py_TYPE(result) == py.Bool_Type || result == py.None) {
        status = result == py.None || py.Object_IsTrue(result) ? S_OK : S_DISCARD;
    } else if (py.Object_HasAttrString(result, "status")) { /* pythonfmu3's Fmi3StepResult */
        PyObject *s = py.Object_GetAttrString(result, "status");
        status = s ? (Status)py.Long_AsLongLong(s) : S_ERROR;
        if (s) py.DecRef(s);
        const char *flags[3] = {"eventHandlingNeeded", "terminateSimulation", "earlyReturn"};
        int *outs[3] = {event, terminate, early};
        for (int i = 0; i < 3; i++) {
            PyObject *f = py.Object_GetAttrString(result, flags[i]);
            if (f && outs[i]) *outs[i] = py.Object_IsTrue(f) > 0;
            if (f) py.DecRef(f);
        }
        if (py.Err_Occurred()) status = report_exception(inst, "do_step");
    } else {
        status = py.Object_IsTrue(result) > 0 ? S_OK : S_DISCARD;
    }
    py.DecRef(result);
    return status;
}

static Status get_state(Instance *inst, void **state) {
    PyObject *s = call(inst, M_GET_STATE, "getting the FMU state", NULL, 0);
    if (!s) return S_ERROR;
    if (*state) py.DecRef((PyObject *)*state);
    *state = s;
    return S_OK;
}

static Status set_state(Instance *inst, void *state) {
    if (!state) {
        emitf(inst, S_ERROR, "logStatusError", "setting the FMU state: the state is NULL");
        return S_ERROR;
    }
    PyObject *arg = (PyObject *)state;
    Status status = call_status(inst, M_SET_STATE, "setting the FMU state", &arg, 1);
    /* a slave that says whether it is stepping (the adapters' "stepping") sets the phase in
       which DoStep is allowed: a state saved while stepping, set after Terminate or Reset */
    if (status == S_OK && py.Object_HasAttrString(inst->slave, "stepping")) {
        PyObject *stepping = py.Object_GetAttrString(inst->slave, "stepping");
        int truth = stepping ? py.Object_IsTrue(stepping) : -1;
        if (stepping) py.DecRef(stepping);
        if (truth < 0) py.Err_Clear();
        else inst->stepping = truth;
    }
    return status;
}

static Status free_state(void **state) {
    if (state && *state) {
        py.DecRef((PyObject *)*state);
        *state = NULL;
    }
    return S_OK;
}

static PyObject *state_bytes(Instance *inst, void *state) {
    if (!state) {
        emitf(inst, S_ERROR, "logStatusError", "serializing the FMU state: the state is NULL");
        return NULL;
    }
    PyObject *arg = (PyObject *)state;
    PyObject *b = call(inst, M_TO_BYTES, "serializing the FMU state", &arg, 1);
    if (b && !PyBytes_Check(b)) {
        py.DecRef(b);
        emitf(inst, S_ERROR, "logStatusError", "serializing the FMU state: _fmu_state_to_bytes did not return bytes");
        return NULL;
    }
    return b;
}

static Status serialized_size(Instance *inst, void *state, size_t *size) {
    PyObject *b = state_bytes(inst, state);
    if (!b) return S_ERROR;
    *size = (size_t)PyBytes_GET_SIZE(b);
    py.DecRef(b);
    return S_OK;
}

static Status serialize(Instance *inst, void *state, char *out, size_t size) {
    PyObject *b = state_bytes(inst, state);
    if (!b) return S_ERROR;
    Status status = S_OK;
    if ((size_t)PyBytes_GET_SIZE(b) > size) {
        emitf(inst, S_ERROR, "logStatusError", "serializing the FMU state: %zd bytes do not fit into %zu",
              PyBytes_GET_SIZE(b), size);
        status = S_ERROR;
    } else {
        memcpy(out, PyBytes_AS_STRING(b), (size_t)PyBytes_GET_SIZE(b));
    }
    py.DecRef(b);
    return status;
}

static Status deserialize(Instance *inst, const char *data, size_t size, void **state) {
    PyObject *b = py.Bytes_FromStringAndSize(data, (Py_ssize_t)size);
    if (!b) return report_exception(inst, "deserializing the FMU state");
    PyObject *s = call(inst, M_FROM_BYTES, "deserializing the FMU state", &b, 1);
    py.DecRef(b);
    if (!s) return S_ERROR;
    if (*state) py.DecRef((PyObject *)*state);
    *state = s;
    return S_OK;
}

/* Reset: a slave class with a reset_instance() method (the project's adapters) returns itself
   to the state it had when it was created, keeping its registered variables; any other slave
   is replaced by a new one, as pythonfmu does. So is one whose reset_instance() fails, after
   a warning that gives the cause (and what it logged before). */
static Status reset(Instance *inst) {
    if (inst->slave && py.Object_HasAttrString(inst->slave, METHOD_NAMES[M_RESET])) {
        PyObject *done = py.Object_VectorcallMethod(method_name[M_RESET], &inst->slave, 1, NULL);
        if (done) {
            py.DecRef(done);
            inst->stepping = 0;
            drain_log(inst);
            return S_OK;
        }
        report_exception_as(inst, "reset_instance() (the slave is created anew instead)", S_WARNING);
    }
    PyObject *slave = new_slave(inst);
    if (!slave) return report_exception(inst, "reset");
    set_slave(inst, slave);
    inst->stepping = 0;
    drain_log(inst);
    return S_OK;
}

static Status unsupported(void *instance, const char *function) {
    emitf((Instance *)instance, S_ERROR, "logStatusError", "%s is not supported by this FMU", function);
    return S_ERROR;
}

/* ==================================================================== FMI 2.0 functions */
#if AUV_FMI_VERSION == 2

#define I ((Instance *)c)

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    (void)n; (void)categories;
    if (!c) return fmi2Error;
    I->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuGUID;
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    if (functions) inst->callbacks = *functions;
    inst->name = copy_text(instanceName);
    inst->logging_on = loggingOn != fmi2False;
    inst->visible = visible != fmi2False;
    if (fmuType != fmi2CoSimulation) {
        emitf(inst, fmi2Error, "logStatusError", "fmi2Instantiate: this FMU supports co-simulation only");
        free_instance(inst);
        return NULL;
    }
    if (!fmuResourceLocation) {
        emitf(inst, fmi2Error, "logStatusError", "fmi2Instantiate: no resource location given (the FMU's Python "
              "code is in its resources folder)");
        free_instance(inst);
        return NULL;
    }
    inst->resources = path_of_uri(fmuResourceLocation);
    return instantiate(inst, "fmi2Instantiate");
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) { free_instance(I); }

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER(I);
    PyObject *args[3] = {py.Float_FromDouble(startTime), stopTimeDefined ? py.Float_FromDouble(stopTime) : py.None,
                         toleranceDefined ? py.Float_FromDouble(tolerance) : py.None};
    if (!stopTimeDefined) py.IncRef(py.None);
    if (!toleranceDefined) py.IncRef(py.None);
    Status s = call_status(I, M_SETUP, "fmi2SetupExperiment", args, 3);
    for (int i = 0; i < 3; i++) py.DecRef(args[i]);
    LEAVE(s);
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(I);
    LEAVE(call_status(I, M_ENTER, "fmi2EnterInitializationMode", NULL, 0));
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(I);
    Status s = call_status(I, M_EXIT, "fmi2ExitInitializationMode", NULL, 0);
    if (s <= S_WARNING) I->stepping = 1;
    LEAVE(s);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(I);
    I->stepping = -1;
    LEAVE(call_status(I, M_TERMINATE, "fmi2Terminate", NULL, 0));
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(I);
    LEAVE(reset(I));
}

#define GETTER2(Name, ctype, method, type)                                                                    \
    FMI2_Export fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) { \
        ENTER(I);                                                                                          \
        LEAVE(get_values(I, method, "fmi2Get" #Name, vr, nvr, value, type));                                  \
    }                                                                                                         \
    FMI2_Export fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const ctype value[]) { \
        ENTER(I);                                                                                          \
        LEAVE(set_values(I, method + 1, "fmi2Set" #Name, vr, nvr, value, type));                              \
    }
GETTER2(Real, fmi2Real, M_GET_REAL, T_REAL)
GETTER2(Integer, fmi2Integer, M_GET_INT, T_INT32)
GETTER2(Boolean, fmi2Boolean, M_GET_BOOL, T_BOOL)
GETTER2(String, fmi2String, M_GET_STRING, T_STRING)

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(I);
    LEAVE(get_state(I, state));
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(I);
    LEAVE(set_state(I, state));
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(I);
    LEAVE(free_state(state));
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(I);
    LEAVE(serialized_size(I, state, size));
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    ENTER(I);
    LEAVE(serialize(I, state, bytes, size));
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    ENTER(I);
    LEAVE(deserialize(I, bytes, size, state));
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                                    const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                                    const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(I);
    LEAVE(do_step(I, currentCommunicationPoint, communicationStepSize, NULL, NULL, NULL));
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetRealStatus");
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

#undef I

/* ==================================================================== FMI 3.0 functions */
#else

#define I ((Instance *)instance)

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                           const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    if (!instance) return fmi3Error;
    I->logging_on = loggingOn;
    return fmi3OK;
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)instantiationToken; (void)eventModeUsed; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->environment = instanceEnvironment;
    inst->log_message = logMessage;
    inst->name = copy_text(instanceName);
    inst->logging_on = loggingOn;
    inst->visible = visible;
    if (!resourcePath) {
        emitf(inst, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: no resource path given (the FMU's "
              "Python code is in its resources folder)");
        free_instance(inst);
        return NULL;
    }
    inst->resources = path_of_uri(resourcePath); /* a plain path; a stray file: URI is accepted too */
    return instantiate(inst, "fmi3InstantiateCoSimulation");
}

FMI3_Export void fmi3FreeInstance(fmi3Instance instance) { free_instance(I); }

FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    ENTER(I);
    PyObject *start = py.Float_FromDouble(startTime);
    Status s = start ? call_status(I, M_SETUP, "fmi3EnterInitializationMode (setup_experiment)", &start, 1)
                     : report_exception(I, "fmi3EnterInitializationMode");
    if (start) py.DecRef(start);
    if (s == S_OK) s = call_status(I, M_ENTER, "fmi3EnterInitializationMode", NULL, 0);
    LEAVE(s);
}

FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(I);
    Status s = call_status(I, M_EXIT, "fmi3ExitInitializationMode", NULL, 0);
    if (s <= S_WARNING) I->stepping = 1;
    LEAVE(s);
}

FMI3_Export fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(I);
    I->stepping = -1;
    LEAVE(call_status(I, M_TERMINATE, "fmi3Terminate", NULL, 0));
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(I);
    LEAVE(reset(I));
}

#define GETTER3(Name, ctype, method, type)                                                                    \
    FMI3_Export fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,     \
                                         ctype values[], size_t nValues) {                                    \
        if (nValues != nvr) {                                                                                 \
            emitf(I, fmi3Error, "logStatusError", "fmi3Get" #Name ": %zu values for %zu value references "    \
                  "(this FMU has scalar variables only)", nValues, nvr);                                      \
            return fmi3Error;                                                                                 \
        }                                                                                                     \
        ENTER(I);                                                                                          \
        LEAVE(get_values(I, method, "fmi3Get" #Name, vr, nvr, values, type));                                 \
    }                                                                                                         \
    FMI3_Export fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,     \
                                         const ctype values[], size_t nValues) {                              \
        if (nValues != nvr) {                                                                                 \
            emitf(I, fmi3Error, "logStatusError", "fmi3Set" #Name ": %zu values for %zu value references "    \
                  "(this FMU has scalar variables only)", nValues, nvr);                                      \
            return fmi3Error;                                                                                 \
        }                                                                                                     \
        ENTER(I);                                                                                          \
        LEAVE(set_values(I, method + 1, "fmi3Set" #Name, vr, nvr, values, type));                             \
    }
GETTER3(Float64, fmi3Float64, M_GET_REAL, T_REAL)
GETTER3(Int32, fmi3Int32, M_GET_INT, T_INT32)
GETTER3(Int64, fmi3Int64, M_GET_INT64, T_INT64)
GETTER3(UInt64, fmi3UInt64, M_GET_UINT64, T_UINT64)
GETTER3(Boolean, fmi3Boolean, M_GET_BOOL, T_BOOL)
GETTER3(String, fmi3String, M_GET_STRING, T_STRING)

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(I);
    LEAVE(get_state(I, state));
}

FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    ENTER(I);
    LEAVE(set_state(I, state));
}

FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(I);
    LEAVE(free_state(state));
}

FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    ENTER(I);
    LEAVE(serialized_size(I, state, size));
}

FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    ENTER(I);
    LEAVE(serialize(I, state, (char *)bytes, size));
}

FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size,
                                               fmi3FMUState *state) {
    ENTER(I);
    LEAVE(deserialize(I, (const char *)bytes, size, state));
}

FMI3_Export fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                                  fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                  fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                  fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(I);
    int event = 0, terminate = 0, early = 0;
    Status s = do_step(I, currentCommunicationPoint, communicationStepSize, &event, &terminate, &early);
    if (eventHandlingNeeded) *eventHandlingNeeded = event;
    if (terminateSimulation) *terminateSimulation = terminate;
    if (earlyReturn) *earlyReturn = early;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = s <= fmi3Warning ? currentCommunicationPoint + communicationStepSize
                                               : currentCommunicationPoint;
    LEAVE(s);
}

/* the functions of FMI 3.0 this co-simulation FMU does not provide */

FMI3_Export fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetFloat32");
}

FMI3_Export fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetInt8");
}

FMI3_Export fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetUInt8");
}

FMI3_Export fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetInt16");
}

FMI3_Export fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetUInt16");
}

FMI3_Export fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetUInt32");
}

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetBinary");
}

FMI3_Export fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    return unsupported(instance, "fmi3GetClock");
}

FMI3_Export fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetFloat32");
}

FMI3_Export fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetInt8");
}

FMI3_Export fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetUInt8");
}

FMI3_Export fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetInt16");
}

FMI3_Export fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetUInt16");
}

FMI3_Export fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetUInt32");
}

FMI3_Export fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    return unsupported(instance, "fmi3SetBinary");
}

FMI3_Export fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    return unsupported(instance, "fmi3SetClock");
}

FMI3_Export fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

FMI3_Export fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

FMI3_Export fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

FMI3_Export fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

FMI3_Export fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3EnterConfigurationMode");
}

FMI3_Export fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3ExitConfigurationMode");
}

FMI3_Export fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

FMI3_Export fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

FMI3_Export fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

FMI3_Export fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

FMI3_Export fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

FMI3_Export fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

FMI3_Export fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

FMI3_Export fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

FMI3_Export fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}

FMI3_Export fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates");
}

FMI3_Export fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3EnterContinuousTimeMode");
}

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep");
}

FMI3_Export fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime");
}

FMI3_Export fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates");
}

FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

FMI3_Export fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators");
}

FMI3_Export fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates");
}

FMI3_Export fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

FMI3_Export fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) {
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators");
}

FMI3_Export fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) {
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates");
}

FMI3_Export fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

FMI3_Export fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}

FMI3_Export fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3EnterEventMode");
}

FMI3_Export fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    
    return unsupported(instance, "fmi3EnterStepMode");
}

#undef I
#endif
