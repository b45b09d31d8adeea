/* The Python backend of the FMI core (core/model.h): a model class written in Python.
 *
 * The FMU's resources/ folder holds the model's package; resources/slavemodule.txt names the
 * module (dotted, under resources/) whose class of the model identifier's name subclasses the
 * project's FmuModel (drc_fmu/fmi/glue.py). The core owns the phases, the values and their
 * checks: fmi2Set* and fmi2Get* never call Python. This file calls the model once per
 * fmi2ExitInitializationMode, fmi2DoStep, fmi2Reset and FMU-state call:
 *
 *   _fmu_bind(memoryview of the core's value array)   at instantiation
 *   _fmu_initialize()    _fmu_step(t, h) -> the outputs (a tuple or list) or None    _fmu_reset()
 *   _fmu_get_state() -> bytes    _fmu_check_state(bytes)    _fmu_set_state(bytes, has_model)
 *
 * Interpreter rules: the host's interpreter when the process has one (Py_IsInitialized: FMPy,
 * libcosimpy); otherwise (a C host) one started here once, Py_InitializeEx(0) so that the host's
 * signal handlers stay, the GIL released right after so that any thread can call in, and never
 * finalized (numpy cannot be imported again after Py_Finalize). Every call takes the GIL around
 * its Python work. A host that frees an instance after its interpreter was finalized (libcosim
 * at process exit) gets the C memory freed and no message. No Python exception escapes: each is
 * turned into the refusal message of the call (fmi2Error from the core). Linked -z nodelete with
 * libpython as an auxiliary dependency (drc_fmu/fmi/build.py says why).
 *
 * Length: the interpreter, the model's loader, errors and log, steps and FMU states of one
 * backend; each part uses the others' helpers, so they stay in one file.
 */
#define _GNU_SOURCE /* RTLD_NOLOAD */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#ifndef PyBUF_WRITE
#define PyBUF_WRITE 0x200 /* memoryobject.h's flag; the 3.10 limited API declares the function only */
#endif

enum { M_BIND, M_INITIALIZE, M_STEP, M_RESET, M_GET_STATE, M_CHECK_STATE, M_SET_STATE, N_METHODS };
static const char *const METHOD_NAMES[N_METHODS] = {
    "_fmu_bind", "_fmu_initialize", "_fmu_step", "_fmu_reset", "_fmu_get_state", "_fmu_check_state",
    "_fmu_set_state",
};

typedef struct {
    PyObject *slave, *log, *describe, *is_discard;
    PyObject *step;             /* slave._fmu_step, bound once: the one call per fmi2DoStep */
    int discard;                /* the last exception was the model's Discard */
    PyObject *method[N_METHODS];
    PyObject *state_bytes;      /* the payload model_state_size prepared */
    int first_output, n_outputs;
} PyModel;

/* ---------------------------------------------------------------- the Python side of the loader */

/* Shared by every FMU of this backend in one process (change the name when its functions change). */
#define HELPER_NAME "_drc_fmu_python_backend_v1"

static const char HELPER_SOURCE[] =
    "import _thread, os, sys, traceback\n"
    "_lock = _thread.RLock()   # host threads may instantiate at once\n"
    "\n"
    "def _folder_of(module):\n"
    "    path = getattr(module, '__file__', None) or ''\n"
    "    return os.path.dirname(path)\n"
    "\n"
    "def model_class(resources, identifier):\n"
    "    with _lock:\n"
    "        with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "            module_name = f.readline().strip()\n"
    "        top = module_name.split('.')[0]\n"
    "        if not module_name or not os.path.isdir(os.path.join(resources, top)) and \\\n"
    "                not os.path.isfile(os.path.join(resources, top + '.py')):\n"
    "            raise ImportError(f'{resources}/slavemodule.txt names {module_name!r}, which is not in {resources}')\n"
    "        loaded = sys.modules.get(top)\n"
    "        if loaded is not None and not os.path.isdir(_folder_of(loaded)):\n"
    "            # an earlier unzip folder of the same build, deleted since: import this folder's copy\n"
    "            for key in [k for k in sys.modules if k == top or k.startswith(top + '.')]:\n"
    "                del sys.modules[key]\n"
    "        if resources not in sys.path:\n"
    "            sys.path.insert(0, resources)\n"
    "        import importlib\n"
    "        module = importlib.import_module(module_name)\n"
    "        found = getattr(module, identifier, None)\n"
    "        if not isinstance(found, type) or not hasattr(found, '_fmu_step'):\n"
    "            raise TypeError(f'{module_name} has no FmuModel subclass named {identifier!r}')\n"
    "        return found\n"
    "\n"
    "def is_discard(exc):\n"
    "    return any(c.__name__ == 'Discard' and c.__module__.endswith('fmi.glue') for c in type(exc).__mro__)\n"
    "\n"
    "def describe(exc):\n"
    "    '''The message of an exception raised by the model: its own words, then where it came from.'''\n"
    "    # a ValueError or a Discard is the model's own refusal: its words; anything else a bug: where\n"
    "    own = isinstance(exc, ValueError) or is_discard(exc)\n"
    "    text = str(exc) if own else f'{type(exc).__name__}: {exc}'\n"
    "    frames = traceback.extract_tb(exc.__traceback__)[-2:]\n"
    "    where = ' <- '.join(f'{os.path.basename(f.filename)}:{f.lineno} {f.name}' for f in reversed(frames))\n"
    "    return text + (f' ({where})' if where and not own else '')\n";

/* ---------------------------------------------------------------- the interpreter */

static void start_interpreter(void)
{
    if (Py_IsInitialized()) return; /* a Python host: its interpreter, never ours to finalize */
#ifdef BRIDGE_LIBPYTHON
    /* The auxiliary dependency loaded libpython into this library's local scope only; extension
     * modules (math, numpy) look the C API up in the global scope: promote it before they load. */
    if (dlopen(BRIDGE_LIBPYTHON, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) == NULL) (void)dlerror();
#endif
    Py_InitializeEx(0);
    (void)PyEval_SaveThread(); /* release the GIL: every call takes it with PyGILState_Ensure */
}

static PyObject *helper_module(void)
{
    PyObject *modules = PyImport_GetModuleDict(); /* borrowed */
    PyObject *module = PyDict_GetItemString(modules, HELPER_NAME), *code, *result;
    if (module) {
        Py_INCREF(module);
        return module;
    }
    code = Py_CompileString(HELPER_SOURCE, "<" HELPER_NAME ">", Py_file_input);
    if (!code) return NULL;
    module = PyModule_New(HELPER_NAME);
    if (module && PyDict_SetItemString(PyModule_GetDict(module), "__builtins__", PyEval_GetBuiltins()) == 0 &&
        (result = PyEval_EvalCode(code, PyModule_GetDict(module), PyModule_GetDict(module))) != NULL) {
        Py_DECREF(result);
        result = PyDict_GetItemString(modules, HELPER_NAME); /* another thread may have won */
        if (result) {
            Py_INCREF(result);
            Py_DECREF(module);
            Py_DECREF(code);
            return result;
        }
        if (PyDict_SetItemString(modules, HELPER_NAME, module) == 0) {
            Py_DECREF(code);
            return module;
        }
    }
    Py_DECREF(code);
    Py_XDECREF(module);
    return NULL;
}

/* ---------------------------------------------------------------- errors and the model's log */

/* The pending Python exception as the refusal message in fmu->msg (prefixed by `what`); clears it. */
static void take_error(FmuInstance *fmu, const char *what)
{
    PyModel *m = (PyModel *)fmu->model;
    PyObject *type, *value, *trace, *text = NULL, *bytes = NULL;
    int interrupted;
    PyErr_Fetch(&type, &value, &trace);
    PyErr_NormalizeException(&type, &value, &trace);
    if (value && trace) PyException_SetTraceback(value, trace);
    interrupted = type && PyErr_GivenExceptionMatches(type, PyExc_KeyboardInterrupt);
    if (m) {
        PyObject *flag = m->is_discard && value ? PyObject_CallFunctionObjArgs(m->is_discard, value, NULL) : NULL;
        m->discard = flag == Py_True;
        Py_XDECREF(flag);
        PyErr_Clear();
    }
    if (m && m->describe && value) text = PyObject_CallFunctionObjArgs(m->describe, value, NULL);
    if (!text && value) {
        PyErr_Clear();
        text = PyObject_Str(value);
    }
    if (text) bytes = PyUnicode_AsEncodedString(text, "utf-8", "backslashreplace");
    PyErr_Clear();
    snprintf(fmu->msg, sizeof fmu->msg, "%s%s", what, bytes ? PyBytes_AsString(bytes) : "a Python exception");
    Py_XDECREF(bytes);
    Py_XDECREF(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(trace);
    if (interrupted) PyErr_SetInterrupt(); /* hand Ctrl-C back to a Python host's main thread */
}

/* Deliver and empty the model's log list of (status, category, message). */
static void drain(FmuInstance *fmu)
{
    PyModel *m = (PyModel *)fmu->model;
    Py_ssize_t i, n;
    if (!m || !m->log || (n = PyList_Size(m->log)) <= 0) {
        PyErr_Clear();
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(m->log, i); /* borrowed */
        long status = -1;
        const char *category = NULL, *text = NULL;
        PyObject *cat = NULL, *msg = NULL;
        if (item && PyTuple_Check(item) && PyTuple_Size(item) == 3) {
            status = PyLong_AsLong(PyTuple_GetItem(item, 0));
            cat = PyUnicode_AsEncodedString(PyTuple_GetItem(item, 1), "utf-8", "backslashreplace");
            msg = PyUnicode_AsEncodedString(PyTuple_GetItem(item, 2), "utf-8", "backslashreplace");
            category = cat ? PyBytes_AsString(cat) : NULL;
            text = msg ? PyBytes_AsString(msg) : NULL;
        }
        PyErr_Clear();
        if (status < fmi2OK || status > fmi2Fatal) status = fmi2Warning; /* unreadable: still shown */
        fmu_log(fmu, (fmi2Status)status, category ? category : "logAll",
                text ? text : "(a log message that could not be read)");
        Py_XDECREF(cat);
        Py_XDECREF(msg);
    }
    if (PyList_SetSlice(m->log, 0, n, NULL) < 0) PyErr_Clear();
}

/* Call method `k` with the arguments (a NULL-terminated list); 0, or 1 with fmu->msg. */
static int call(FmuInstance *fmu, int k, const char *what, PyObject *a, PyObject *b)
{
    PyModel *m = (PyModel *)fmu->model;
    PyObject *result = PyObject_CallMethodObjArgs(m->slave, m->method[k], a, b, NULL);
    if (!result) {
        take_error(fmu, what);
        drain(fmu);
        return 1;
    }
    Py_DECREF(result);
    drain(fmu);
    return 0;
}

/* ---------------------------------------------------------------- the backend */

static int outputs_of_table(int *first)
{
    int vr, n = 0;
    *first = -1;
    for (vr = 0; vr < FMU_NVARS; vr++)
        if (FMU_VARS[vr].causality == FMU_OUTPUT) {
            if (*first < 0) *first = vr;
            n++;
        }
    return n;
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The folder of a resource location: file:///p, file:/p, file://localhost/p or a plain path,
 * percent-decoded, without a trailing slash. NULL for another host in the URI, an empty path or
 * no memory. */
static char *resources_path(const char *uri)
{
    const char *p = uri;
    char *path, *q;
    size_t len;
    if (!strncmp(p, "file:", 5)) {
        p += 5;
        if (!strncmp(p, "//localhost/", 12)) p += 11;
        else if (!strncmp(p, "///", 3)) p += 2;
        else if (!strncmp(p, "//", 2)) return NULL;
    }
    path = malloc(strlen(p) + 1);
    if (!path) return NULL;
    for (q = path; *p; p++) {
        if (*p == '%' && hex_digit(p[1]) >= 0 && hex_digit(p[2]) >= 0) {
            *q++ = (char)(hex_digit(p[1]) * 16 + hex_digit(p[2]));
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    len = strlen(path);
    while (len > 1 && path[len - 1] == '/') path[--len] = '\0';
    if (len == 0) { /* no folder: the model would be looked up in the host's working folder */
        free(path);
        return NULL;
    }
    return path;
}

int model_new(FmuInstance *fmu, const char *resources)
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    PyModel *m;
    PyGILState_STATE gil;
    PyObject *helper = NULL, *cls = NULL, *folder = NULL, *identifier = NULL, *memory = NULL, *kwargs = NULL;
    PyObject *args = NULL;
    char *path = resources ? resources_path(resources) : NULL;
    int k, failed = 1;
    if (!path) {
        snprintf(fmu->msg, sizeof fmu->msg, "the resource location must be a local folder (file:///...): "
                 "the model's Python code is there");
        return 1;
    }
    m = (PyModel *)calloc(1, sizeof *m);
    fmu->model = m;
    if (!m) {
        free(path);
        snprintf(fmu->msg, sizeof fmu->msg, "out of memory");
        return 1;
    }
    m->n_outputs = outputs_of_table(&m->first_output);
    pthread_once(&once, start_interpreter);
    gil = PyGILState_Ensure();
    for (k = 0; k < N_METHODS; k++)
        if (!(m->method[k] = PyUnicode_InternFromString(METHOD_NAMES[k]))) goto done;
    if (!(helper = helper_module())) goto done;
    m->describe = PyObject_GetAttrString(helper, "describe");
    m->is_discard = PyObject_GetAttrString(helper, "is_discard");
    /* the class has the model identifier's name (pythonfmu's rule); this binary is its FMU's own */
    identifier = PyUnicode_FromString(FMU_MODEL_NAME);
    folder = PyUnicode_DecodeFSDefault(path);
    if (!m->describe || !identifier || !folder) goto done;
    cls = PyObject_CallMethod(helper, "model_class", "OO", folder, identifier);
    if (!cls) goto done;
    args = PyTuple_New(0);
    kwargs = args ? Py_BuildValue("{s:s,s:O}", "instance_name", fmu->name, "resources", folder) : NULL;
    if (kwargs) m->slave = PyObject_Call(cls, args, kwargs);
    if (!m->slave) goto done;
    m->step = PyObject_GetAttrString(m->slave, "_fmu_step");
    if (!m->step) goto done;
    m->log = PyObject_GetAttrString(m->slave, "_log");
    if (!m->log || !PyList_Check(m->log)) {
        PyErr_SetString(PyExc_TypeError, "the model's _log must be a list");
        goto done;
    }
    memory = PyMemoryView_FromMemory((char *)fmu->s.value, sizeof fmu->s.value, PyBUF_WRITE);
    if (!memory) goto done;
    failed = call(fmu, M_BIND, "", memory, NULL);
    if (!failed) drain(fmu);
done:
    if (failed && PyErr_Occurred()) take_error(fmu, "");
    Py_XDECREF(memory);
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    Py_XDECREF(cls);
    Py_XDECREF(folder);
    Py_XDECREF(identifier);
    Py_XDECREF(helper);
    PyGILState_Release(gil);
    free(path);
    return failed;
}

void model_free(FmuInstance *fmu)
{
    PyModel *m = (PyModel *)fmu->model;
    int k;
    if (!m) return;
    /* after the interpreter was finalized (a host freeing at exit) its objects are gone with it:
     * free the C memory, say nothing */
    if (Py_IsInitialized()) {
        PyGILState_STATE gil = PyGILState_Ensure();
        drain(fmu);
        for (k = 0; k < N_METHODS; k++) Py_CLEAR(m->method[k]);
        Py_CLEAR(m->state_bytes);
        Py_CLEAR(m->log);
        Py_CLEAR(m->describe);
        Py_CLEAR(m->is_discard);
        Py_CLEAR(m->step);
        Py_CLEAR(m->slave);
        PyGILState_Release(gil);
    }
    free(m);
    fmu->model = NULL;
}

#define WITH_GIL(expression) \
    int status_; \
    PyGILState_STATE gil_; \
    if (!Py_IsInitialized()) { \
        snprintf(fmu->msg, sizeof fmu->msg, "the Python interpreter of this process has been finalized"); \
        return 1; \
    } \
    gil_ = PyGILState_Ensure(); \
    status_ = (expression); \
    PyGILState_Release(gil_); \
    return status_;

int model_reset(FmuInstance *fmu)
{
    WITH_GIL(call(fmu, M_RESET, "", NULL, NULL))
}

/* 0 when outputs first..first+n of the values are finite; else 1 with the message. `when` is
 * "initialization" or NULL for the step from t. */
static int outputs_finite(FmuInstance *fmu, const char *when, double t)
{
    PyModel *m = (PyModel *)fmu->model;
    char a[32], b[32];
    int i;
    for (i = 0; i < m->n_outputs; i++) {
        double x = fmu->s.value[m->first_output + i];
        if (!isfinite(x)) {
            snprintf(fmu->msg, sizeof fmu->msg, "%s%s%s produced %s = %s; outputs keep their last finite values; "
                     "reset the FMU or restore a saved state", when ? when : "step at t = ",
                     when ? "" : fmu_num(b, t), when ? "" : " s", FMU_VARS[m->first_output + i].name, fmu_num(a, x));
            return 1;
        }
    }
    return 0;
}

static int initialize(FmuInstance *fmu)
{
    return call(fmu, M_INITIALIZE, "", NULL, NULL) || outputs_finite(fmu, "initialization", 0.0);
}

int model_initialize(FmuInstance *fmu)
{
    WITH_GIL(initialize(fmu))
}

void model_preview(FmuInstance *fmu)
{
    (void)fmu; /* the outputs are computed at fmi2ExitInitializationMode */
}

/* The outputs `_fmu_step` returned (a tuple or list, one number per output) into the values; None:
 * the model wrote them itself. 0, or 1 with the message. */
static int take_outputs(FmuInstance *fmu, PyObject *result, double *outputs)
{
    PyModel *m = (PyModel *)fmu->model;
    int list = PyList_Check(result), i;
    Py_ssize_t n;
    if (result == Py_None) return 0;
    if (!list && !PyTuple_Check(result)) {
        snprintf(fmu->msg, sizeof fmu->msg, "_fmu_step returned neither a tuple, a list nor None");
        return 1;
    }
    n = list ? PyList_Size(result) : PyTuple_Size(result);
    if (n != m->n_outputs) {
        snprintf(fmu->msg, sizeof fmu->msg, "step returned %ld values for the %d outputs", (long)n, m->n_outputs);
        return 1;
    }
    for (i = 0; i < m->n_outputs; i++) {
        double x = PyFloat_AsDouble(list ? PyList_GetItem(result, i) : PyTuple_GetItem(result, i));
        if (x == -1.0 && PyErr_Occurred()) {
            take_error(fmu, "");
            {
                char text[sizeof fmu->msg];
                memcpy(text, fmu->msg, sizeof text);
                snprintf(fmu->msg, sizeof fmu->msg, "output %s: %.900s", FMU_VARS[m->first_output + i].name, text);
            }
            return 1;
        }
        outputs[i] = x;
    }
    return 0;
}

static int step(FmuInstance *fmu, double t, double h)
{
    PyModel *m = (PyModel *)fmu->model;
    double saved[FMU_NVARS];
    double *outputs = fmu->s.value + (m->n_outputs ? m->first_output : 0);
    PyObject *pt = PyFloat_FromDouble(t), *ph = PyFloat_FromDouble(h), *result = NULL;
    int failed = 1;
    m->discard = 0;
    memcpy(saved, outputs, sizeof(double) * (size_t)m->n_outputs);
    if (pt && ph) result = PyObject_CallFunctionObjArgs(m->step, pt, ph, NULL);
    if (!result) {
        take_error(fmu, "");
        drain(fmu);
    } else {
        failed = take_outputs(fmu, result, outputs);
        Py_DECREF(result);
        if (m->log && PyList_Size(m->log) > 0) drain(fmu);
    }
    if (failed && m->discard) {
        failed = MODEL_DISCARD;     /* the outputs stay those of the last step taken */
    } else if (failed) {
        char text[sizeof fmu->msg], a[32];
        memcpy(text, fmu->msg, sizeof text);
        snprintf(fmu->msg, sizeof fmu->msg, "step at t = %s s failed (%.900s); reset the FMU or restore a saved "
                 "state", fmu_num(a, t), text);
    } else {
        failed = outputs_finite(fmu, NULL, t);
    }
    if (failed) memcpy(outputs, saved, sizeof(double) * (size_t)m->n_outputs);   /* no NaN reaches the host */
    Py_XDECREF(pt);
    Py_XDECREF(ph);
    return failed;
}

int model_step(FmuInstance *fmu, double t, double h)
{
    WITH_GIL(step(fmu, t, h))
}

/* -------------------------------------------------------------- FMU state */
static int prepare_state(FmuInstance *fmu)
{
    PyModel *m = (PyModel *)fmu->model;
    PyObject *bytes = PyObject_CallMethodObjArgs(m->slave, m->method[M_GET_STATE], NULL);
    Py_CLEAR(m->state_bytes);
    if (!bytes || !PyBytes_Check(bytes)) {
        if (bytes) PyErr_SetString(PyExc_TypeError, "_fmu_get_state must return bytes");
        Py_XDECREF(bytes);
        take_error(fmu, "");
        return 1;
    }
    m->state_bytes = bytes;
    drain(fmu);
    return 0;
}

size_t model_state_size(FmuInstance *fmu)
{
    PyModel *m = (PyModel *)fmu->model;
    PyGILState_STATE gil;
    size_t size = 0;
    if (!Py_IsInitialized()) {
        snprintf(fmu->msg, sizeof fmu->msg, "the Python interpreter of this process has been finalized");
        return 0;
    }
    gil = PyGILState_Ensure();
    if (prepare_state(fmu) == 0) size = (size_t)PyBytes_Size(m->state_bytes);
    PyGILState_Release(gil);
    return size;
}

void model_state_write(FmuInstance *fmu, void *to)
{
    PyModel *m = (PyModel *)fmu->model;
    PyGILState_STATE gil = PyGILState_Ensure();
    if (m->state_bytes) {
        memcpy(to, PyBytes_AsString(m->state_bytes), (size_t)PyBytes_Size(m->state_bytes));
        Py_CLEAR(m->state_bytes);
    }
    PyGILState_Release(gil);
}

static int has_model(const FmuCore *core)
{
    return (core->phase & (PH_STEP | PH_TERMINATED | PH_ERROR)) != 0;
}

const char *model_state_problem(const FmuInstance *fmu, const FmuCore *core, const void *payload, size_t size)
{
    PyModel *m = (PyModel *)fmu->model;
    PyGILState_STATE gil;
    PyObject *bytes, *result = NULL;
    const char *why = NULL;
    (void)core;
    if (!Py_IsInitialized()) return "the Python interpreter of this process has been finalized";
    gil = PyGILState_Ensure();
    bytes = PyBytes_FromStringAndSize((const char *)payload, (Py_ssize_t)size);
    if (bytes) result = PyObject_CallMethodObjArgs(m->slave, m->method[M_CHECK_STATE], bytes, NULL);
    if (!result) {
        PyErr_Clear();
        why = "the model's part is not a state of this FMU (not plain data, truncated or not finite)";
    }
    Py_XDECREF(result);
    Py_XDECREF(bytes);
    PyGILState_Release(gil);
    return why;
}

int model_state_restore(FmuInstance *fmu, const FmuCore *core, const void *payload, size_t size)
{
    PyObject *bytes, *flag;
    int failed = 1;
    PyGILState_STATE gil;
    if (!Py_IsInitialized()) {
        snprintf(fmu->msg, sizeof fmu->msg, "the Python interpreter of this process has been finalized");
        return 1;
    }
    gil = PyGILState_Ensure();
    bytes = PyBytes_FromStringAndSize((const char *)payload, (Py_ssize_t)size);
    flag = PyBool_FromLong(has_model(core));
    if (bytes && flag) failed = call(fmu, M_SET_STATE, "", bytes, flag);
    else take_error(fmu, "");
    Py_XDECREF(bytes);
    Py_XDECREF(flag);
    PyGILState_Release(gil);
    return failed;
}
