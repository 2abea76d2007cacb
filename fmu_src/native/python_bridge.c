/* python_bridge.c: the model of the native layer of the project's Python FMUs (FMI 2.0 and 3.0,
 * co-simulation and, for a slave with the model-exchange protocol, model exchange), in place of
 * pythonfmu's and pythonfmu3's binaries: each call of the core (fmu_core.h) becomes a call of the
 * FMU's slave object, an instance of a class deriving from pythonfmu's Fmi2Slave or pythonfmu3's
 * Fmi3SlaveBase.
 *
 * Model exchange: a slave that has the method model_exchange() is told at instantiation that it
 * runs as model exchange, and then serves continuous_state_count(), get_continuous_states(),
 * set_continuous_states(x), get_derivatives() and set_time(t) (fmu_src/adapters.py); it has no
 * events and no event indicators, and the nominal values of its states are 1.
 *
 * Compiled by cosim/build/native_layer.py with fmi2_functions.c or fmi3_functions.c, against the
 * headers of the Python the FMU is built with and with Py_LIMITED_API = 3.11 (python_api.h): a
 * process of any Python from 3.11 on runs the FMU, whose modules come as sources beside the
 * bytecode of the Python it was built with. What it guarantees to the host, whatever it is:
 *
 *  - Python: the process's, or the one started for it (python_start.c); every call takes the
 *    GIL with PyGILState_Ensure/Release.
 *  - Isolation: the FMU's own modules are imported by loader.py (compiled in as a string) into a
 *    table of the FMU's own; other FMUs and the host keep theirs. The loader and its table are one
 *    per process (keyed by the FMU's code digest), whichever copy of this library runs: an FMU
 *    reloaded from a fresh folder is not imported again. Every import of an FMU's code runs under
 *    the loader's one lock.
 *  - Errors: a Python exception becomes an error status and one line naming the cause on the
 *    host's logger (the traceback too while debug logging is on), called once the GIL is
 *    released, the slave's text never as the logger's format; if Python or a module cannot be
 *    found, the instantiation returns NULL and the logger names what is missing, the interpreter
 *    found and the fix.
 */
#define Py_LIMITED_API 0x030B0000
#include "python_api.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"
#include "fmu_layer_loader.h" /* LOADER_SOURCE: fmu_src/native/loader.py as a C string */

/* the loader's functions (the process's, whichever copy set them up) and interned names */
static int python_ready = 0; /* the loader set up (set with the GIL held) */
static char loader_problem[1400];
static PyObject *loader_load, *loader_describe, *loader_traceback;

enum { M_SETUP, M_ENTER, M_EXIT, M_STEP, M_TERMINATE, M_GET_STATE, M_SET_STATE, M_TO_BYTES, M_FROM_BYTES,
       M_GET_REAL, M_SET_REAL, M_GET_INT, M_SET_INT, M_GET_INT64, M_SET_INT64, M_GET_UINT64, M_SET_UINT64,
       M_GET_BOOL, M_SET_BOOL, M_GET_STRING, M_SET_STRING, M_RESET, M_MODEL_EXCHANGE, M_STATE_COUNT,
       M_GET_STATES, M_SET_STATES, M_DERIVATIVES, M_SET_TIME, M_COUNT };
/* the slave's methods: pythonfmu's name, pythonfmu3's where it differs */
static const char *const METHOD_NAMES[M_COUNT][2] = {
    {"setup_experiment"}, {"enter_initialization_mode"}, {"exit_initialization_mode"}, {"do_step"},
    {"terminate"}, {"_get_fmu_state"}, {"_set_fmu_state"}, {"_fmu_state_to_bytes"}, {"_fmu_state_from_bytes"},
    {"get_real", "get_float64"}, {"set_real", "set_float64"}, {"get_integer", "get_int32"},
    {"set_integer", "set_int32"}, {"get_int64"}, {"set_int64"}, {"get_uint64"}, {"set_uint64"},
    {"get_boolean"}, {"set_boolean"}, {"get_string"}, {"set_string"},
    {"reset_instance"}, /* optional: a slave that has it is reset in place (see reset()) */
    /* the model-exchange protocol (a slave with model_exchange() has the others) */
    {"model_exchange"}, {"continuous_state_count"}, {"get_continuous_states"}, {"set_continuous_states"},
    {"get_derivatives"}, {"set_time"},
};
static PyObject *method_name[M_COUNT];

static const char *method(int m) {
    return FMU_FMI_VERSION == 3 && METHOD_NAMES[m][1] ? METHOD_NAMES[m][1] : METHOD_NAMES[m][0];
}

/* the type checks of the limited API, without its macros (they would call functions not resolved) */
static int has_flag(PyObject *o, unsigned long flag) { return (py.Type_GetFlags(Py_TYPE(o)) & flag) != 0; }
#define is_list(o) has_flag((o), Py_TPFLAGS_LIST_SUBCLASS)
#define is_dict(o) has_flag((o), Py_TPFLAGS_DICT_SUBCLASS)
#define is_bytes(o) has_flag((o), Py_TPFLAGS_BYTES_SUBCLASS)

/* Python ready for FMUs: found, running, and the loader set up (under the GIL, not under the start
 * lock: a thread that holds the GIL may wait for that lock). */
static int ensure_python(const char *resources) {
    if (python_locate(resources) != 0) return -1;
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
    if (shared && is_dict(shared)) {
        loader_load = py.Dict_GetItemString(shared, "load");
        loader_describe = py.Dict_GetItemString(shared, "describe_exception");
        loader_traceback = py.Dict_GetItemString(shared, "format_traceback");
        if (loader_load) py.IncRef(loader_load);
        if (loader_describe) py.IncRef(loader_describe);
        if (loader_traceback) py.IncRef(loader_traceback);
        for (int i = 0; i < M_COUNT; i++) method_name[i] = py.Unicode_InternFromString(method(i));
    }
    /* loader_* and method_name stay referenced for the life of the process; this copy's
     * namespace only while its functions are the shared ones */
    if (ns) py.DecRef(ns);
    if (code) py.DecRef(code);
    if (result) py.DecRef(result);
    int ok = result && loader_load && loader_describe && loader_traceback;
    if (!ok) {
        py.Err_Clear();
        snprintf(loader_problem, sizeof loader_problem, "the FMU loader could not be set up in %s", python_found());
    }
    if (ok) python_ready = 1;
    py.GILState_Release(gil);
    return ok ? 0 : -1;
}

/* ------------------------------------------------------------------------- instances */

/* A message logged while this thread held the GIL: the host's logger is called after the GIL
 * is released (a logger that waits for another thread of the host, which waits for the GIL in
 * an FMI call, would otherwise deadlock the process). */
typedef struct Pending {
    struct Pending *next;
    FmuStatus status;
    char *category;
    char *message;
} Pending;

typedef struct {
    FmuHost host;           /* first: the per-standard files log through it */
    char *resources;        /* folder, without a trailing '/' */
    PyObject *cls;          /* the slave class */
    PyObject *slave;        /* the slave instance */
    PyObject *log_queue;    /* slave.log_queue, drained after each call */
    PyObject *strings;      /* the strings of the last get_string, alive until the next */
    PyObject *vr_list[2];   /* the last value-reference lists of a get and a set, reused when equal */
    unsigned int *vr_copy[2];
    size_t vr_n[2];
    bool visible;
    size_t nx;              /* model exchange: the number of continuous states (fixed) */
    Pending *pending;       /* messages logged while the GIL was held, sent after its release */
    Pending **pending_tail;
} Instance;

static _Thread_local int gil_held = 0; /* > 0 while this thread holds the GIL taken by this layer */

/* send one message to the host's logger now, or queue it while the GIL is held */
static void emit(Instance *inst, FmuStatus status, const char *category, const char *message) {
    if (!inst) return;
    if (gil_held > 0) {
        Pending *m = malloc(sizeof *m);
        if (m && (m->category = fmu_copy_text(category)) && (m->message = fmu_copy_text(message))) {
            m->next = NULL;
            m->status = status;
            if (!inst->pending_tail) inst->pending_tail = &inst->pending;
            *inst->pending_tail = m;
            inst->pending_tail = &m->next;
            return;
        }
        if (m) { free(m->category); free(m); }
    }
    fmu_emit(&inst->host, status, category, message);
}

/* send the queued messages (GIL released) */
static void flush_log(Instance *inst) {
    if (!inst) return;
    while (inst->pending) {
        Pending *m = inst->pending;
        inst->pending = m->next;
        fmu_emit(&inst->host, m->status, m->category, m->message);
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

__attribute__((format(printf, 3, 4)))
static void emitf(Instance *inst, FmuStatus status, const char *format, ...) {
    char message[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    emit(inst, status, fmu_category(status), message);
}

/* forward the slave's queued LogMsg objects to the host (GIL held) */
static void drain_log(Instance *inst) {
    PyObject *q = inst->log_queue;
    if (!q || !is_list(q)) return;
    Py_ssize_t n = py.List_Size(q);
    if (n <= 0) return;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = py.List_GetItem(q, i);
        PyObject *st = py.Object_GetAttrString(item, "status");
        PyObject *cat = py.Object_GetAttrString(item, "category");
        PyObject *msg = py.Object_GetAttrString(item, "msg");
        long long code = st ? py.Long_AsLongLong(st) : FMU_ERROR;
        if (py.Err_Occurred()) { py.Err_Clear(); code = FMU_ERROR; }
        const char *category = cat && cat != py.None ? py.Unicode_AsUTF8(cat) : NULL;
        if (!category) { py.Err_Clear(); category = fmu_category((FmuStatus)code); }
        const char *text = msg ? py.Unicode_AsUTF8(msg) : NULL;
        if (!text) { py.Err_Clear(); text = "(a log message that is not text)"; }
        if (code > FMU_OK || inst->host.logging_on) {
            /* pythonfmu's (FMI 2.0) convention: the text is a printf format without arguments, a
             * '%' written '%%'. It is never given to the host's logger as its format (a '%s' or '%n'
             * in it would crash the host): '%%' becomes '%', any other '%' stays as it is. */
            char *plain = FMU_FMI_VERSION == 2 ? malloc(strlen(text) + 1) : NULL;
            if (plain) {
                char *o = plain;
                for (const char *c = text; *c; c++) {
                    *o++ = *c;
                    if (c[0] == '%' && c[1] == '%') c++;
                }
                *o = '\0';
            }
            emit(inst, (FmuStatus)code, category, plain ? plain : text);
            free(plain);
        }
        if (st) py.DecRef(st);
        if (cat) py.DecRef(cat);
        if (msg) py.DecRef(msg);
    }
    py.List_SetSlice(q, 0, n, NULL);
}

/* Report the pending Python exception (GIL held) with status `level`: one line "<what> failed:
 * <cause>", the traceback too while debug logging is on; the exception is cleared. `what` names
 * the FMI function. Returns FMU_ERROR. */
static FmuStatus report_exception_as(Instance *inst, const char *what, FmuStatus level) {
    const char *category = level == FMU_WARNING ? "logStatusWarning" : "logStatusError";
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
    char message[4096];
    snprintf(message, sizeof message, "%s failed: %s", what, line);
    emit(inst, level, category, message);
    if (inst->host.logging_on && value) {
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
    return FMU_ERROR;
}

static FmuStatus report_exception(Instance *inst, const char *what) {
    return report_exception_as(inst, what, FMU_ERROR);
}

/* Call slave.<method>(args...) (GIL held); NULL after reporting an exception. */
static PyObject *call(Instance *inst, int m, const char *what, PyObject *const *args, size_t n) {
    PyObject *full[4];
    full[0] = inst->slave;
    for (size_t i = 0; i < n; i++) full[i + 1] = args[i];
    PyObject *result = py.Object_VectorcallMethod(method_name[m], full, n + 1, NULL);
    if (!result) report_exception(inst, what);
    else drain_log(inst);
    return result;
}

/* Call a method that returns nothing of interest; its status. */
static FmuStatus call_status(Instance *inst, int m, const char *what, PyObject *const *args, size_t n) {
    PyObject *result = call(inst, m, what, args, n);
    if (!result) return FMU_ERROR;
    py.DecRef(result);
    return FMU_OK;
}

/* the instance with the GIL taken; LEAVE releases it, sends the queued messages and returns */
#define ENTER(instance)                                                                     \
    if (!(instance)) return FMU_ERROR;                                                      \
    Instance *I = (Instance *)(instance);                                                   \
    PyGILState_STATE gil_ = take_gil()
#define LEAVE(value) do { FmuStatus r_ = (value); release_gil(gil_); flush_log(I); return r_; } while (0)

/* "fmi2<name>" or "fmi3<name>" */
static const char *fmi_name(char *buffer, size_t size, const char *name) {
    snprintf(buffer, size, "fmi%d%s", FMU_FMI_VERSION, name);
    return buffer;
}

static PyObject *new_slave(Instance *inst) {
    PyObject *kwargs = py.Dict_New(), *args = py.Tuple_New(0), *slave = NULL;
    PyObject *name = py.Unicode_FromString(inst->host.instance_name), *res = py.Unicode_FromString(inst->resources);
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

static void free_instance(void *instance) {
    Instance *inst = instance;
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
    free(inst->resources);
    fmu_host_free(&inst->host);
    free(inst);
}

/* Tell a new slave that it runs as model exchange (GIL held); 0 after logging why it cannot. */
static int enter_model_exchange(Instance *inst, const char *fmi_function) {
    if (!py.Object_HasAttrString(inst->slave, METHOD_NAMES[M_MODEL_EXCHANGE][0])) {
        emitf(inst, FMU_ERROR, "%s: this FMU's model offers co-simulation only (its slave class has no "
              "model_exchange())", fmi_function);
        return 0;
    }
    char what[200];
    snprintf(what, sizeof what, "%s (model_exchange)", fmi_function);
    if (call_status(inst, M_MODEL_EXCHANGE, what, NULL, 0) != FMU_OK) return 0;
    PyObject *count = call(inst, M_STATE_COUNT, what, NULL, 0);
    long long n = count ? py.Long_AsLongLong(count) : -1;
    if (count) py.DecRef(count);
    if (py.Err_Occurred()) {
        report_exception(inst, what);
        return 0;
    }
    if (n < 0) {
        if (count) emitf(inst, FMU_ERROR, "%s: continuous_state_count() returned %lld", what, n);
        return 0;
    }
    inst->nx = (size_t)n;
    return 1;
}

/* Create the slave of a new instance; NULL (after logging why) on failure. */
static void *create_slave(Instance *inst, const char *fmi_function) {
    char record[1200];
    snprintf(record, sizeof record, "%s/%s", inst->resources, "auv_cosim_python.txt");
    FILE *f = fopen(record, "rb"); /* every FMU with this layer has it */
    if (!f) {
        emitf(inst, FMU_FATAL, "%s: cannot read %s: %s (is the resource location right?)", fmi_function, record,
              strerror(errno));
        free_instance(inst);
        return NULL;
    }
    fclose(f);
    if (ensure_python(inst->resources) != 0) {
        emitf(inst, FMU_FATAL, "%s: %s", fmi_function, python_ready || !loader_problem[0] ? python_problem()
                                                                                           : loader_problem);
        free_instance(inst);
        return NULL;
    }
    char digest[128];
    python_record_value(inst->resources, "digest", digest, sizeof digest);
    PyGILState_STATE gil = take_gil();
    PyObject *args[3] = {py.Unicode_FromString(inst->resources), py.Unicode_FromString(digest),
                         py.Long_FromLongLong(FMU_FMI_VERSION)};
    if (args[0] && args[1] && args[2]) inst->cls = py.Object_Vectorcall(loader_load, args, 3, NULL);
    for (int i = 0; i < 3; i++) if (args[i]) py.DecRef(args[i]);
    PyObject *slave = NULL;
    if (!inst->cls) {
        char what[1400];
        snprintf(what, sizeof what, "%s: importing the FMU's Python code from %s into %s", fmi_function,
                 inst->resources, python_found());
        report_exception(inst, what);
    } else if (!(slave = new_slave(inst))) {
        report_exception(inst, "creating the slave");
    } else {
        set_slave(inst, slave);
        if (inst->host.interface == FMU_MODEL_EXCHANGE && !enter_model_exchange(inst, fmi_function)) slave = NULL;
        drain_log(inst);
    }
    release_gil(gil);
    flush_log(inst);
    if (!slave) { free_instance(inst); return NULL; }
    return inst;
}

static void *instantiate(const FmuHost *host, FmuInterface interface, const char *token, const char *resources,
                         bool visible) {
    (void)token;
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    if (!fmu_host_copy(&inst->host, host)) {
        free(inst);
        return NULL;
    }
    inst->visible = visible;
    const char *function = FMU_FMI_VERSION == 2                 ? "fmi2Instantiate"
                           : interface == FMU_MODEL_EXCHANGE ? "fmi3InstantiateModelExchange"
                                                             : "fmi3InstantiateCoSimulation";
    if (!resources) {
        emitf(inst, FMU_ERROR, "%s: no resource %s given (the FMU's Python code is in its resources folder)",
              function, FMU_FMI_VERSION == 2 ? "location" : "path");
        free_instance(inst);
        return NULL;
    }
    inst->resources = fmu_copy_text(resources);
    if (!inst->resources) {
        emitf(inst, FMU_FATAL, "%s: out of memory", function);
        free_instance(inst);
        return NULL;
    }
    return create_slave(inst, function);
}

static FmuStatus set_debug_logging(void *instance, bool on, size_t n, const char *const categories[]) {
    (void)n, (void)categories;
    ((Instance *)instance)->host.logging_on = on;
    return FMU_OK;
}

static FmuStatus setup_experiment(void *instance, bool tolerance_defined, double tolerance, double start,
                                  bool stop_defined, double stop) {
    ENTER(instance);
    FmuStatus s;
    if (FMU_FMI_VERSION == 2) {
        PyObject *args[3] = {py.Float_FromDouble(start), stop_defined ? py.Float_FromDouble(stop) : py.None,
                             tolerance_defined ? py.Float_FromDouble(tolerance) : py.None};
        if (!stop_defined) py.IncRef(py.None);
        if (!tolerance_defined) py.IncRef(py.None);
        s = args[0] && args[1] && args[2] ? call_status(I, M_SETUP, "fmi2SetupExperiment", args, 3)
                                          : report_exception(I, "fmi2SetupExperiment");
        for (int i = 0; i < 3; i++) if (args[i]) py.DecRef(args[i]);
    } else { /* pythonfmu3's setup_experiment takes the start time alone */
        PyObject *begin = py.Float_FromDouble(start);
        s = begin ? call_status(I, M_SETUP, "fmi3EnterInitializationMode (setup_experiment)", &begin, 1)
                  : report_exception(I, "fmi3EnterInitializationMode");
        if (begin) py.DecRef(begin);
    }
    LEAVE(s);
}

static FmuStatus enter_initialization_mode(void *instance) {
    char name[64];
    ENTER(instance);
    LEAVE(call_status(I, M_ENTER, fmi_name(name, sizeof name, "EnterInitializationMode"), NULL, 0));
}

static FmuStatus exit_initialization_mode(void *instance) {
    char name[64];
    ENTER(instance);
    LEAVE(call_status(I, M_EXIT, fmi_name(name, sizeof name, "ExitInitializationMode"), NULL, 0));
}

static FmuStatus terminate(void *instance) {
    char name[64];
    ENTER(instance);
    LEAVE(call_status(I, M_TERMINATE, fmi_name(name, sizeof name, "Terminate"), NULL, 0));
}

/* Reset: a slave class with a reset_instance() method (the project's adapters) returns itself
   to the state it had when it was created, keeping its registered variables; any other slave
   is replaced by a new one, as pythonfmu does. So is one whose reset_instance() fails, after
   a warning that gives the cause (and what it logged before). */
static FmuStatus reset(void *instance) {
    ENTER(instance);
    if (I->slave && py.Object_HasAttrString(I->slave, METHOD_NAMES[M_RESET][0])) {
        PyObject *done = py.Object_VectorcallMethod(method_name[M_RESET], &I->slave, 1, NULL);
        if (done) {
            py.DecRef(done);
            drain_log(I);
            LEAVE(FMU_OK);
        }
        report_exception_as(I, "reset_instance() (the slave is created anew instead)", FMU_WARNING);
    }
    PyObject *slave = new_slave(I);
    if (!slave) LEAVE(report_exception(I, "reset"));
    set_slave(I, slave);
    drain_log(I);
    LEAVE(FMU_OK);
}

/* ------------------------------------------------------------------------------ variables */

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
        py.List_SetItem(list, (Py_ssize_t)i, v);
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
static FmuStatus get_values(void *instance, int m, const char *what, const unsigned int *vr, size_t n, void *out,
                            int type) {
    if (n == 0) return FMU_OK;
    ENTER(instance);
    PyObject *vrs = vr_list(I, 0, vr, n);
    if (!vrs) LEAVE(report_exception(I, what));
    PyObject *result = call(I, m, what, &vrs, 1);
    py.DecRef(vrs);
    if (!result) LEAVE(FMU_ERROR);
    PyObject *seq = py.Sequence_Fast(result, "the getter did not return a sequence");
    py.DecRef(result);
    if (!seq) LEAVE(report_exception(I, what));
    Py_ssize_t size = py.Sequence_Size(seq);
    if ((size_t)size != n) {
        py.DecRef(seq);
        emitf(I, FMU_ERROR, "%s: the slave returned %zd values for %zu value references", what, size, n);
        LEAVE(FMU_ERROR);
    }
    int list = is_list(seq);
    for (size_t i = 0; i < n; i++) {
        PyObject *x = list ? py.List_GetItem(seq, (Py_ssize_t)i) : py.Tuple_GetItem(seq, (Py_ssize_t)i);
        if (!x) break;
        switch (type) {
        case T_REAL: ((double *)out)[i] = py.Float_AsDouble(x); break;
        case T_INT32: ((int32_t *)out)[i] = (int32_t)py.Long_AsLongLong(x); break;
        case T_INT64: ((int64_t *)out)[i] = py.Long_AsLongLong(x); break;
        case T_UINT64: ((uint64_t *)out)[i] = py.Long_AsUnsignedLongLong(x); break;
        case T_BOOL: ((bool *)out)[i] = py.Object_IsTrue(x) > 0; break;
        case T_STRING: ((const char **)out)[i] = py.Unicode_AsUTF8(x); break;
        }
    }
    if (py.Err_Occurred()) { py.DecRef(seq); LEAVE(report_exception(I, what)); }
    if (type == T_STRING) { /* the strings stay valid until the next get of strings */
        if (I->strings) py.DecRef(I->strings);
        I->strings = seq;
    } else {
        py.DecRef(seq);
    }
    LEAVE(FMU_OK);
}

/* set: slave.<method>(vrs, values) with `values` converted from `in` */
static FmuStatus set_values(void *instance, int m, const char *what, const unsigned int *vr, size_t n, const void *in,
                            int type) {
    if (n == 0) return FMU_OK;
    ENTER(instance);
    PyObject *values = py.List_New((Py_ssize_t)n);
    if (!values) LEAVE(report_exception(I, what));
    for (size_t i = 0; i < n; i++) {
        PyObject *x = NULL;
        switch (type) {
        case T_REAL: x = py.Float_FromDouble(((const double *)in)[i]); break;
        case T_INT32: x = py.Long_FromLongLong(((const int32_t *)in)[i]); break;
        case T_INT64: x = py.Long_FromLongLong(((const int64_t *)in)[i]); break;
        case T_UINT64: x = py.Long_FromUnsignedLongLong(((const uint64_t *)in)[i]); break;
        case T_BOOL: x = py.Bool_FromLong(((const bool *)in)[i]); break;
        case T_STRING: {
            const char *s = ((const char *const *)in)[i];
            x = py.Unicode_FromString(s ? s : "");
            break;
        }
        }
        if (!x) { py.DecRef(values); LEAVE(report_exception(I, what)); }
        py.List_SetItem(values, (Py_ssize_t)i, x);
    }
    PyObject *vrs = vr_list(I, 1, vr, n);
    if (!vrs) { py.DecRef(values); LEAVE(report_exception(I, what)); }
    PyObject *args[2] = {vrs, values};
    FmuStatus status = call_status(I, m, what, args, 2);
    py.DecRef(vrs);
    py.DecRef(values);
    LEAVE(status);
}

typedef const char *text;

#define ACCESSORS(kind, ctype, get, set, type, name2, name3)                                                       \
    static FmuStatus get_##kind(void *instance, const unsigned int vr[], size_t n, ctype values[]) {               \
        return get_values(instance, get, FMU_FMI_VERSION == 2 ? "fmi2Get" name2 : "fmi3Get" name3, vr, n, values,  \
                          type);                                                                                   \
    }                                                                                                              \
    static FmuStatus set_##kind(void *instance, const unsigned int vr[], size_t n, const ctype values[]) {         \
        return set_values(instance, set, FMU_FMI_VERSION == 2 ? "fmi2Set" name2 : "fmi3Set" name3, vr, n, values,  \
                          type);                                                                                   \
    }
ACCESSORS(float64, double, M_GET_REAL, M_SET_REAL, T_REAL, "Real", "Float64")
ACCESSORS(int32, int32_t, M_GET_INT, M_SET_INT, T_INT32, "Integer", "Int32")
ACCESSORS(int64, int64_t, M_GET_INT64, M_SET_INT64, T_INT64, "Int64", "Int64")
ACCESSORS(uint64, uint64_t, M_GET_UINT64, M_SET_UINT64, T_UINT64, "UInt64", "UInt64")
ACCESSORS(boolean, bool, M_GET_BOOL, M_SET_BOOL, T_BOOL, "Boolean", "Boolean")
ACCESSORS(string, text, M_GET_STRING, M_SET_STRING, T_STRING, "String", "String")

/* --------------------------------------------------------------------------- co-simulation */

static FmuStatus do_step(void *instance, double t, double h, bool *event, bool *terminate, bool *early) {
    ENTER(instance);
    PyObject *args[2] = {py.Float_FromDouble(t), py.Float_FromDouble(h)};
    PyObject *result = args[0] && args[1] ? call(I, M_STEP, "do_step", args, 2) : NULL;
    if (args[0]) py.DecRef(args[0]);
    if (args[1]) py.DecRef(args[1]);
    if (!result) LEAVE(FMU_ERROR);
    FmuStatus status;
    if (Py_TYPE(result) == py.Bool_Type || result == py.None) {
        status = result == py.None || py.Object_IsTrue(result) ? FMU_OK : FMU_DISCARD;
    } else if (py.Object_HasAttrString(result, "status")) { /* pythonfmu3's Fmi3StepResult */
        PyObject *s = py.Object_GetAttrString(result, "status");
        status = s ? (FmuStatus)py.Long_AsLongLong(s) : FMU_ERROR;
        if (s) py.DecRef(s);
        const char *flags[3] = {"eventHandlingNeeded", "terminateSimulation", "earlyReturn"};
        bool *outs[3] = {event, terminate, early};
        for (int i = 0; i < 3; i++) {
            PyObject *f = py.Object_GetAttrString(result, flags[i]);
            if (f && outs[i]) *outs[i] = py.Object_IsTrue(f) > 0;
            if (f) py.DecRef(f);
        }
        if (py.Err_Occurred()) status = report_exception(I, "do_step");
    } else {
        status = py.Object_IsTrue(result) > 0 ? FMU_OK : FMU_DISCARD;
    }
    py.DecRef(result);
    LEAVE(status);
}

/* -------------------------------------------------------------------------- model exchange */

/* the n numbers of a sequence the slave returned into `out` (GIL held); FMU_ERROR after logging */
static FmuStatus doubles_of(Instance *inst, PyObject *result, double out[], size_t n, const char *what) {
    PyObject *seq = py.Sequence_Fast(result, "the slave did not return a sequence");
    if (!seq) return report_exception(inst, what);
    Py_ssize_t size = py.Sequence_Size(seq);
    if ((size_t)size != n) {
        py.DecRef(seq);
        emitf(inst, FMU_ERROR, "%s: the slave returned %zd values, the FMU has %zu", what, size, n);
        return FMU_ERROR;
    }
    int list = is_list(seq);
    for (size_t i = 0; i < n; i++) {
        PyObject *x = list ? py.List_GetItem(seq, (Py_ssize_t)i) : py.Tuple_GetItem(seq, (Py_ssize_t)i);
        out[i] = x ? py.Float_AsDouble(x) : 0.0;
    }
    py.DecRef(seq);
    return py.Err_Occurred() ? report_exception(inst, what) : FMU_OK;
}

/* slave.<method>() -> n numbers into `out` */
static FmuStatus get_vector(void *instance, int m, const char *what, double out[], size_t n) {
    ENTER(instance);
    PyObject *result = call(I, m, what, NULL, 0);
    if (!result) LEAVE(FMU_ERROR);
    FmuStatus status = doubles_of(I, result, out, n, what);
    py.DecRef(result);
    LEAVE(status);
}

static FmuStatus number_of_continuous_states(void *instance, size_t *nx) {
    *nx = ((Instance *)instance)->nx;
    return FMU_OK;
}

/* n is the count the slave has; FMU_ERROR after logging that it is not */
static FmuStatus check_count(void *instance, const char *function, size_t n, const char *what) {
    Instance *inst = instance;
    if (n == inst->nx) return FMU_OK;
    emitf(inst, FMU_ERROR, "%s: %zu %s given, the FMU has %zu", function, n, what, inst->nx);
    return FMU_ERROR;
}

static FmuStatus get_continuous_states(void *instance, double x[], size_t nx) {
    char name[64];
    const char *function = fmi_name(name, sizeof name, "GetContinuousStates");
    FmuStatus status = check_count(instance, function, nx, "continuous states");
    return status != FMU_OK ? status : get_vector(instance, M_GET_STATES, function, x, nx);
}

static FmuStatus get_derivatives(void *instance, double dx[], size_t nx) {
    char name[64];
    const char *function = fmi_name(name, sizeof name,
                                    FMU_FMI_VERSION == 2 ? "GetDerivatives" : "GetContinuousStateDerivatives");
    FmuStatus status = check_count(instance, function, nx, "state derivatives");
    return status != FMU_OK ? status : get_vector(instance, M_DERIVATIVES, function, dx, nx);
}

static FmuStatus set_continuous_states(void *instance, const double x[], size_t nx) {
    char name[64];
    const char *function = fmi_name(name, sizeof name, "SetContinuousStates");
    FmuStatus status = check_count(instance, function, nx, "continuous states");
    if (status != FMU_OK) return status;
    ENTER(instance);
    PyObject *values = py.List_New((Py_ssize_t)nx);
    if (!values) LEAVE(report_exception(I, function));
    for (size_t i = 0; i < nx; i++) {
        PyObject *v = py.Float_FromDouble(x[i]);
        if (!v) { py.DecRef(values); LEAVE(report_exception(I, function)); }
        py.List_SetItem(values, (Py_ssize_t)i, v);
    }
    status = call_status(I, M_SET_STATES, function, &values, 1);
    py.DecRef(values);
    LEAVE(status);
}

static FmuStatus set_time(void *instance, double time) {
    char name[64];
    ENTER(instance);
    PyObject *t = py.Float_FromDouble(time);
    FmuStatus status = t ? call_status(I, M_SET_TIME, fmi_name(name, sizeof name, "SetTime"), &t, 1)
                         : report_exception(I, "SetTime");
    if (t) py.DecRef(t);
    LEAVE(status);
}

static FmuStatus get_nominals(void *instance, double nominals[], size_t nx) {
    char name[64];
    FmuStatus status = check_count(instance, fmi_name(name, sizeof name, "GetNominalsOfContinuousStates"), nx,
                                   "nominals");
    for (size_t i = 0; status == FMU_OK && i < nx; i++) nominals[i] = 1.0;
    return status;
}

/* ------------------------------------------------------------------------------ FMU state */

static FmuStatus get_state(void *instance, void **state) {
    ENTER(instance);
    PyObject *s = call(I, M_GET_STATE, "getting the FMU state", NULL, 0);
    if (!s) LEAVE(FMU_ERROR);
    if (*state) py.DecRef((PyObject *)*state);
    *state = s;
    LEAVE(FMU_OK);
}

static FmuStatus set_state(void *instance, void *state) {
    ENTER(instance);
    if (!state) {
        emitf(I, FMU_ERROR, "setting the FMU state: the state is NULL");
        LEAVE(FMU_ERROR);
    }
    PyObject *arg = (PyObject *)state;
    LEAVE(call_status(I, M_SET_STATE, "setting the FMU state", &arg, 1));
}

static FmuStatus free_state(void *instance, void **state) {
    ENTER(instance);
    if (*state) {
        py.DecRef((PyObject *)*state);
        *state = NULL;
    }
    LEAVE(FMU_OK);
}

/* the bytes of a state (GIL held); NULL after logging why */
static PyObject *state_bytes(Instance *inst, void *state) {
    if (!state) {
        emitf(inst, FMU_ERROR, "serializing the FMU state: the state is NULL");
        return NULL;
    }
    PyObject *arg = (PyObject *)state;
    PyObject *b = call(inst, M_TO_BYTES, "serializing the FMU state", &arg, 1);
    if (b && !is_bytes(b)) {
        py.DecRef(b);
        emitf(inst, FMU_ERROR, "serializing the FMU state: _fmu_state_to_bytes did not return bytes");
        return NULL;
    }
    return b;
}

static FmuStatus serialized_size(void *instance, void *state, size_t *size) {
    ENTER(instance);
    PyObject *b = state_bytes(I, state);
    if (!b) LEAVE(FMU_ERROR);
    *size = (size_t)py.Bytes_Size(b);
    py.DecRef(b);
    LEAVE(FMU_OK);
}

static FmuStatus serialize(void *instance, void *state, unsigned char out[], size_t size) {
    ENTER(instance);
    PyObject *b = state_bytes(I, state);
    if (!b) LEAVE(FMU_ERROR);
    FmuStatus status = FMU_OK;
    size_t n = (size_t)py.Bytes_Size(b);
    if (n > size) {
        emitf(I, FMU_ERROR, "serializing the FMU state: %zu bytes do not fit into %zu", n, size);
        status = FMU_ERROR;
    } else {
        memcpy(out, py.Bytes_AsString(b), n);
    }
    py.DecRef(b);
    LEAVE(status);
}

static FmuStatus deserialize(void *instance, const unsigned char data[], size_t size, void **state) {
    ENTER(instance);
    PyObject *b = py.Bytes_FromStringAndSize((const char *)data, (Py_ssize_t)size);
    if (!b) LEAVE(report_exception(I, "deserializing the FMU state"));
    PyObject *s = call(I, M_FROM_BYTES, "deserializing the FMU state", &b, 1);
    py.DecRef(b);
    if (!s) LEAVE(FMU_ERROR);
    if (*state) py.DecRef((PyObject *)*state);
    *state = s;
    LEAVE(FMU_OK);
}

const FmuModel FMU_MODEL = {
    .instantiate = instantiate,
    .free_instance = free_instance,
    .set_debug_logging = set_debug_logging,
    .setup_experiment = setup_experiment,
    .enter_initialization_mode = enter_initialization_mode,
    .exit_initialization_mode = exit_initialization_mode,
    .terminate = terminate,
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
