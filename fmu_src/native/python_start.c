/* python_start.c: find the Python that runs the FMU's slave class, and start it if the process
 * has none.
 *
 * If the process already runs an initialized interpreter of Python 3.11 or later, it is used.
 * Otherwise the libpython recorded by the builder in resources/auv_cosim_python.txt (or the one
 * named by the environment variable AUV_COSIM_LIBPYTHON) is loaded with RTLD_GLOBAL and
 * initialized with an isolated configuration (no PYTHONHOME, PYTHONPATH, user site, nor signal
 * handlers of the host's environment), its prefix found from the recorded executable or from the
 * library's own location; then the GIL is released. The interpreter is never finalized: not when
 * an instance is freed, not when the library is unloaded (it is linked with -z nodelete, so
 * dlclose never unmaps code that Python objects still reference), not at exit. The copies of the
 * layer (one per FMU) start Python once, under a lock on the libpython file.
 *
 * Every C-API function is resolved with dlsym (python_api.h): a host that loads the layer with
 * RTLD_NOW succeeds and gets a clear message if Python is missing or too old.
 */
#define _GNU_SOURCE 1 /* dladdr */
#include "python_api.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#define LIBPYTHON_ENV "AUV_COSIM_LIBPYTHON"
#define PYTHON_FILE "auv_cosim_python.txt"
/* "malloc" or "malloc_debug": the allocator of a Python this layer starts (the isolated
 * configuration ignores PYTHONMALLOC; valgrind needs Python's blocks to be malloc's) */
#define PYTHONMALLOC_ENV "AUV_COSIM_PYTHONMALLOC"

PythonApi py;

/* the functions of starting a Python, whose structures are those of the headers' version */
static struct {
    PyThreadState *(*Eval_SaveThread)(void);
    void (*PreConfig_InitIsolatedConfig)(PyPreConfig *);
    PyStatus (*PreInitialize)(const PyPreConfig *);
    void (*Config_InitIsolatedConfig)(PyConfig *);
    PyStatus (*Config_SetBytesString)(PyConfig *, wchar_t **, const char *);
    PyStatus (*InitializeFromConfig)(const PyConfig *);
    void (*Config_Clear)(PyConfig *);
    int (*Status_Exception)(PyStatus);
} start;

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;
static int api_ready = 0;     /* Python found and running (set under python_lock) */
static int python_failed = 0; /* its start failed: problem says why, never tried again */
static char problem[2048];
static char found[1100];

const char *python_problem(void) { return problem; }
const char *python_found(void) { return found; }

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

void python_record_value(const char *resources, const char *key, char *out, size_t size) {
    char text[4096] = "", path[1200];
    snprintf(path, sizeof path, "%s/%s", resources, PYTHON_FILE);
    read_text(path, text, sizeof text);
    text_value(text, key, out, size);
}

static int is_file(const char *path) {
    struct stat st;
    return path[0] && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static void *symbol(void *handle, const char *name, int *missing) {
    void *p = dlsym(handle, name);
    if (!p && !*missing) {
        *missing = 1;
        snprintf(problem, sizeof problem, "the Python C-API function %s was not found (%s)", name, found);
    }
    return p;
}

static int resolve_api(void *h) {
    int missing = 0;
#define R(field, name) *(void **)&py.field = symbol(h, name, &missing)
    R(IsInitialized, "Py_IsInitialized"); R(GetVersion, "Py_GetVersion");
    R(GILState_Ensure, "PyGILState_Ensure"); R(GILState_Release, "PyGILState_Release");
    R(IncRef, "Py_IncRef"); R(DecRef, "Py_DecRef"); R(Type_GetFlags, "PyType_GetFlags");
    R(Unicode_FromString, "PyUnicode_FromString"); R(Unicode_InternFromString, "PyUnicode_InternFromString");
    R(Unicode_AsUTF8, "PyUnicode_AsUTF8"); R(Float_FromDouble, "PyFloat_FromDouble");
    R(Float_AsDouble, "PyFloat_AsDouble"); R(Long_FromUnsignedLong, "PyLong_FromUnsignedLong");
    R(Long_FromLongLong, "PyLong_FromLongLong"); R(Long_FromUnsignedLongLong, "PyLong_FromUnsignedLongLong");
    R(Long_AsLongLong, "PyLong_AsLongLong"); R(Long_AsUnsignedLongLong, "PyLong_AsUnsignedLongLong");
    R(Bool_FromLong, "PyBool_FromLong"); R(Object_IsTrue, "PyObject_IsTrue");
    R(Object_GetAttrString, "PyObject_GetAttrString"); R(Object_HasAttrString, "PyObject_HasAttrString");
    R(Object_Call, "PyObject_Call"); R(Object_VectorcallMethod, "PyObject_VectorcallMethod");
    R(Object_Vectorcall, "PyObject_Vectorcall");
    R(List_New, "PyList_New"); R(List_Size, "PyList_Size"); R(List_GetItem, "PyList_GetItem");
    R(List_SetItem, "PyList_SetItem"); R(List_SetSlice, "PyList_SetSlice");
    R(Sequence_Fast, "PySequence_Fast"); R(Sequence_Size, "PySequence_Size");
    R(Tuple_New, "PyTuple_New"); R(Tuple_GetItem, "PyTuple_GetItem");
    R(Dict_New, "PyDict_New"); R(Dict_SetItemString, "PyDict_SetItemString");
    R(Dict_GetItemString, "PyDict_GetItemString"); R(Eval_GetBuiltins, "PyEval_GetBuiltins");
    R(CompileString, "Py_CompileString"); R(Eval_EvalCode, "PyEval_EvalCode");
    R(Err_Occurred, "PyErr_Occurred"); R(Err_Fetch, "PyErr_Fetch");
    R(Err_NormalizeException, "PyErr_NormalizeException"); R(Err_Clear, "PyErr_Clear");
    R(Exception_SetTraceback, "PyException_SetTraceback");
    R(Bytes_FromStringAndSize, "PyBytes_FromStringAndSize"); R(Bytes_Size, "PyBytes_Size");
    R(Bytes_AsString, "PyBytes_AsString");
    R(None, "_Py_NoneStruct"); R(Bool_Type, "PyBool_Type");
#undef R
    return missing ? -1 : 0;
}

static int resolve_start(void *h) {
    int missing = 0;
#define R(field, name) *(void **)&start.field = symbol(h, name, &missing)
    R(Eval_SaveThread, "PyEval_SaveThread");
    R(PreConfig_InitIsolatedConfig, "PyPreConfig_InitIsolatedConfig"); R(PreInitialize, "Py_PreInitialize");
    R(Config_InitIsolatedConfig, "PyConfig_InitIsolatedConfig"); R(Config_SetBytesString, "PyConfig_SetBytesString");
    R(InitializeFromConfig, "Py_InitializeFromConfig"); R(Config_Clear, "PyConfig_Clear");
    R(Status_Exception, "PyStatus_Exception");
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
        start.PreConfig_InitIsolatedConfig(&pre);
        if (strcmp(allocator, "malloc") == 0) pre.allocator = PYMEM_ALLOCATOR_MALLOC;
        else if (strcmp(allocator, "malloc_debug") == 0) pre.allocator = PYMEM_ALLOCATOR_MALLOC_DEBUG;
        else {
            snprintf(problem, sizeof problem, "%s=%.100s: expected 'malloc' or 'malloc_debug' (or unset "
                     "for Python's own allocator)", PYTHONMALLOC_ENV, allocator);
            return -1;
        }
        PyStatus pre_status = start.PreInitialize(&pre);
        if (start.Status_Exception(pre_status)) {
            snprintf(problem, sizeof problem, "Python (%s) could not be pre-initialized: %s", found,
                     pre_status.err_msg ? pre_status.err_msg : "unknown error");
            return -1;
        }
    }
    PyConfig config;
    start.Config_InitIsolatedConfig(&config);
    PyStatus status;
    char home[1024];
    if (is_file(executable)) {
        /* the interpreter's own executable: its prefix, or its virtualenv's, is found from it */
        status = start.Config_SetBytesString(&config, &config.program_name, executable);
        if (!start.Status_Exception(status))
            status = start.Config_SetBytesString(&config, &config.executable, executable);
    } else {
        prefix_of_library(library, home, sizeof home);
        status = start.Config_SetBytesString(&config, &config.home, home);
    }
    if (!start.Status_Exception(status)) status = start.InitializeFromConfig(&config);
    start.Config_Clear(&config);
    if (start.Status_Exception(status)) {
        snprintf(problem, sizeof problem, "Python (%s) could not be initialized: %s%s%s", found,
                 status.func ? status.func : "", status.func ? ": " : "",
                 status.err_msg ? status.err_msg : "unknown error");
        return -1;
    }
    start.Eval_SaveThread(); /* release the GIL: every FMI call takes it with PyGILState_Ensure */
    return 0;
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

/* Whether the Python of `handle` can run the FMUs (0), else `problem` says why: the version
 * first, since a missing C-API function of an old Python would hide the real cause. The version
 * comes from the constant Py_Version (Python 3.11 on), not from Py_GetVersion, which formats it
 * anew into a static buffer at each call: another FMU's copy of this layer may be starting that
 * Python in another thread and rewriting the buffer as it is read. Py_GetVersion (in every
 * Python) names an older one. `starting`: this layer would start it (its version must be the
 * headers'). */
static int version_fits(void *handle, int starting) {
    int missing = 0, major = 0, minor = 0;
    char version[32];
    const unsigned long *hex = (const unsigned long *)dlsym(handle, "Py_Version");
    if (hex) {
        major = (int)((*hex >> 24) & 0xff);
        minor = (int)((*hex >> 16) & 0xff);
        snprintf(version, sizeof version, "%d.%d.%d", major, minor, (int)((*hex >> 8) & 0xff));
    } else {
        *(void **)&py.GetVersion = symbol(handle, "Py_GetVersion", &missing);
        if (missing) return -1;
        snprintf(version, sizeof version, "%s", py.GetVersion());
        if (sscanf(version, "%d.%d", &major, &minor) != 2) major = minor = 0;
    }
    if (major != 3 || minor < PYTHON_MINIMUM_MINOR) {
        snprintf(problem, sizeof problem,
                 "this FMU was built for Python %d.%d, but %s is Python %.20s, and the FMU needs Python 3.%d or later "
                 "(fix: run it in a process of Python 3.%d or later; a host without Python starts the Python the "
                 "FMU was built with, so rebuild it with the one to start)", PY_MAJOR_VERSION, PY_MINOR_VERSION, found,
                 version, PYTHON_MINIMUM_MINOR, PYTHON_MINIMUM_MINOR);
        return -1;
    }
    if (starting && (major != PY_MAJOR_VERSION || minor != PY_MINOR_VERSION)) {
        snprintf(problem, sizeof problem,
                 "this FMU starts the Python it was built for, Python %d.%d, but %s is Python %.20s (fix: set %s to "
                 "a libpython%d.%d.so.1.0, run the FMU in a Python process, or rebuild it with Python %d.%d)",
                 PY_MAJOR_VERSION, PY_MINOR_VERSION, found, version, LIBPYTHON_ENV, PY_MAJOR_VERSION,
                 PY_MINOR_VERSION, major, minor);
        return -1;
    }
    return 0;
}

int python_locate(const char *resources) {
    pthread_mutex_lock(&python_lock);
    if (api_ready) { pthread_mutex_unlock(&python_lock); return 0; }
    if (python_failed) { pthread_mutex_unlock(&python_lock); return -1; } /* problem is kept */
    char library[1024], executable[1024];
    python_record_value(resources, "library", library, sizeof library);
    python_record_value(resources, "executable", executable, sizeof executable);
    const char *override = getenv(LIBPYTHON_ENV);
    if (override && override[0]) {
        snprintf(library, sizeof library, "%s", override);
        executable[0] = '\0'; /* the override's own prefix, from its location */
    }
    void *handle = NULL;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        handle = RTLD_DEFAULT; /* the process has Python (a Python program, or a host that links it) */
        snprintf(found, sizeof found, "the Python of the process");
    } else if (library[0] && (handle = dlopen(library, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD))) {
        snprintf(found, sizeof found, "%s, already loaded", library); /* by another library */
    } else if (library[0] && is_file(library)) {
        handle = dlopen(library, RTLD_NOW | RTLD_GLOBAL);
        if (!handle) {
            snprintf(problem, sizeof problem, "%s could not be loaded: %s", library, dlerror());
            goto fail;
        }
        snprintf(found, sizeof found, "%s", library);
    } else {
        snprintf(problem, sizeof problem,
                 "no Python found: the process has none and the libpython %s%s%s does not exist "
                 "(fix: install Python %d.%d built with --enable-shared there, or set %s to the full path of a "
                 "libpython%d.%d.so.1.0)",
                 library[0] ? library : "(not recorded)", override && override[0] ? " named by " : "",
                 override && override[0] ? LIBPYTHON_ENV : (library[0] ? " recorded in the FMU" : ""),
                 PY_MAJOR_VERSION, PY_MINOR_VERSION, LIBPYTHON_ENV, PY_MAJOR_VERSION, PY_MINOR_VERSION);
        goto fail;
    }
    int (*initialized)(void) = (int (*)(void))dlsym(handle, "Py_IsInitialized");
    int starting = !initialized || !initialized();
    if (version_fits(handle, starting) != 0) goto fail;
    if (resolve_api(handle) != 0) goto fail;
    if (starting) {
        if (resolve_start(handle) != 0) goto fail;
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
