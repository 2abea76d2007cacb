/* python_api.h: the Python C-API functions the native layer calls, resolved at run time with
 * dlsym (the layer has no undefined Python symbol), and the start-up of Python (python_start.c).
 *
 * Every function here exists with the same signature in every Python from 3.11 on, and the
 * bridge (python_bridge.c) is compiled with Py_LIMITED_API = 3.11, so that no macro reaches
 * into a structure that differs between versions: the layer runs the FMUs in a process of any
 * such Python. Only the start-up of a Python (python_start.c, PyConfig) is tied to the version
 * of the headers, and it starts that version only.
 */
#ifndef PYTHON_API_H
#define PYTHON_API_H

#define PY_SSIZE_T_CLEAN
#include <Python.h> /* types and constants only: every function is called through `py` */

/* the oldest Python whose process can run the FMUs: the stable ABI the bridge is compiled for */
#define PYTHON_MINIMUM_MINOR 11

typedef struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
    PyGILState_STATE (*GILState_Ensure)(void);
    void (*GILState_Release)(PyGILState_STATE);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    unsigned long (*Type_GetFlags)(PyTypeObject *);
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
    Py_ssize_t (*List_Size)(PyObject *);
    PyObject *(*List_GetItem)(PyObject *, Py_ssize_t);
    int (*List_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    int (*List_SetSlice)(PyObject *, Py_ssize_t, Py_ssize_t, PyObject *);
    PyObject *(*Sequence_Fast)(PyObject *, const char *);
    Py_ssize_t (*Sequence_Size)(PyObject *);
    PyObject *(*Tuple_New)(Py_ssize_t);
    PyObject *(*Tuple_GetItem)(PyObject *, Py_ssize_t);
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
    Py_ssize_t (*Bytes_Size)(PyObject *);
    char *(*Bytes_AsString)(PyObject *);
    PyObject *None;
    PyTypeObject *Bool_Type;
} PythonApi;

extern PythonApi py;

/* Find Python for the FMU whose resources folder is `resources`: the process's (any Python of
 * at least 3.11), else the libpython recorded in the FMU or named by AUV_COSIM_LIBPYTHON, loaded
 * and started (the version of the headers only). 0 when `py` is ready, else python_problem()
 * says why; a failed start is never tried again. Thread-safe. */
int python_locate(const char *resources);
const char *python_problem(void);
/* the Python found: "the Python of the process", or the library's path */
const char *python_found(void);
/* the value of `key` in the FMU's record of its Python (resources/auv_cosim_python.txt), "" if none */
void python_record_value(const char *resources, const char *key, char *out, size_t size);

#endif /* PYTHON_API_H */
