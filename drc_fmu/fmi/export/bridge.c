/*
 * bridge.c - the FMI 2.0 co-simulation binary of the project's pythonfmu-style FMUs.
 *
 * A pythonfmu FMU is a Python class (a subclass of pythonfmu.fmi2slave.Fmi2Slave) in a script under
 * resources/, named by resources/slavemodule.txt. This library exports every function of
 * fmi2Functions.h and answers each one by calling that class (drc_fmu/fmi/glue.py is the project's
 * base class). It replaces pythonfmu 0.7.0's prebuilt export library, whose defects are measured in
 * docs/third-party.md section 7; the design choices below answer them:
 *
 * - The interpreter is the host's when the process has one (Py_IsInitialized: FMPy, libcosimpy).
 *   Otherwise (a C host) it is started once, Py_InitializeEx(0) so that the host's signal handlers
 *   stay, the GIL released right after so that any thread of the host can call in, and it is never
 *   finalized (numpy cannot be imported again after Py_Finalize). No object of this library has a
 *   destructor: nothing runs at exit(), so nothing can touch freed memory there.
 * - Every FMI function takes the GIL (PyGILState_Ensure/Release) around all of its Python work.
 * - The model script is imported fresh for every new resources folder, under a module name unique
 *   to that folder, and found again in sys.modules when the folder is the same: it is never executed
 *   again inside the namespace of another (maybe deleted) folder's module.
 * - No Python exception escapes and none is left pending: an exception with an integer attribute
 *   `fmi2_status` (the glue's FmuStatusError) is answered with that status and its message, any
 *   other with fmi2Error, its message and its traceback. fmi2Fatal is returned only when no instance
 *   can continue (the interpreter is gone). Messages at fmi2Warning or worse always reach the host's
 *   logger; fmi2OK messages only with loggingOn (and the categories of fmi2SetDebugLogging).
 * - Each fmi2Get / fmi2Set of N variables is one Python call with lists of N value references and
 *   values (get_real(vrs), set_real(vrs, values), ...), as pythonfmu's contract defines them.
 * - An FMU state is a small box around the object _get_fmu_state() returned; serialization goes
 *   through the class's _fmu_state_to_bytes / _fmu_state_from_bytes.
 *
 * Built by drc_fmu.fmi.export (cc -std=c99, Py_LIMITED_API 3.10, the FMI headers of FMPy), linked
 * -z nodelete with the build interpreter's libpython as an auxiliary dependency: see link_flags().
 */
#define _GNU_SOURCE /* dladdr, RTLD_NOLOAD, strdup */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* ---------------------------------------------------------------- the Python side of the loader */

/* Name under which the helper below lives in sys.modules (shared by every FMU built with this
 * bridge in one process; change the version when the helper's functions change). */
#define HELPER_NAME "_fmi2_bridge_helper_v1"

/* Finding the model class and describing an exception are clearer in Python than in C. */
static const char HELPER_SOURCE[] =
    "import os, sys, traceback\n"
    "\n"
    "def _is_slave(c):\n"
    "    # by name, not identity: the FMU's resources and the host may each bring a copy of pythonfmu\n"
    "    return isinstance(c, type) and any(b.__name__ == 'Fmi2Slave' and b.__module__ == 'pythonfmu.fmi2slave'\n"
    "                                       for b in c.__mro__[1:])\n"
    "\n"
    "def model_class(resources, identifier):\n"
    "    with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "        module_name = f.readline().strip()\n"
    "    script = os.path.join(resources, module_name + '.py')\n"
    "    if not module_name or not os.path.isfile(script):\n"
    "        raise ImportError(f'{resources}/slavemodule.txt names the module {module_name!r}, '\n"
    "                          f'but there is no {script}')\n"
    "    # one module per folder: a new unzip folder gets a fresh import, the same folder its module\n"
    "    name = '%s__fmu_%x' % (module_name, hash(resources) & 0xFFFFFFFFFFFF)\n"
    "    module = sys.modules.get(name)\n"
    "    if module is None or getattr(module, '__file__', None) != script:\n"
    "        if resources not in sys.path:\n"
    "            sys.path.insert(0, resources)   # the script's own imports (its package, pythonfmu)\n"
    "        import importlib.util\n"
    "        spec = importlib.util.spec_from_file_location(name, script)\n"
    "        module = importlib.util.module_from_spec(spec)\n"
    "        sys.modules[name] = module          # pickle finds the script's classes by module name\n"
    "        try:\n"
    "            spec.loader.exec_module(module)\n"
    "        except BaseException:\n"
    "            del sys.modules[name]\n"
    "            raise\n"
    "    found = getattr(module, identifier, None)  # pythonfmu: model identifier = class name\n"
    "    if _is_slave(found):\n"
    "        return found\n"
    "    classes = [c for c in vars(module).values() if _is_slave(c)]\n"
    "    own = [c for c in classes if c.__module__ == name] or classes\n"
    "    if not own:\n"
    "        raise TypeError(f'{script} defines no subclass of pythonfmu.Fmi2Slave')\n"
    "    return max(own, key=lambda c: len(c.__mro__))  # the most derived: not an imported base\n"
    "\n"
    "def failure(exc, where):\n"
    "    '''(status, message, traceback text, deliberate) of an exception raised by the model.'''\n"
    "    trace = ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip()\n"
    "    status = getattr(exc, 'fmi2_status', None)\n"
    "    if isinstance(status, int) and 1 <= status <= 4:\n"
    "        return int(status), str(exc), trace, True\n"
    "    return 3, f'{where}: {type(exc).__name__}: {exc}', trace, False\n";

/* ---------------------------------------------------------------- the interpreter */

static pthread_once_t interpreter_once = PTHREAD_ONCE_INIT;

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

/* ---------------------------------------------------------------- an instance */

enum Method {
    M_SETUP, M_ENTER_INIT, M_EXIT_INIT, M_DO_STEP, M_TERMINATE, M_LOG_QUEUE,
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_GET_STATE, M_SET_STATE, M_STATE_TO_BYTES, M_STATE_FROM_BYTES, N_METHODS
};

static const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step", "terminate",
    "_get_log_queue", "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
};

enum Kind { REAL, INTEGER, BOOLEAN, STRING };

#define INSTANCE_MAGIC 0x42524447u /* catches a pointer that is not (or no longer) an instance */
#define STATE_MAGIC 0x53544154u

typedef struct {
    uint32_t magic;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    char *name;      /* instance name */
    char *resources; /* the resources folder, a path */
    int visible, logging_on;
    char **categories; /* of fmi2SetDebugLogging; none: all */
    size_t n_categories;
    /* Python objects, touched only with the GIL held */
    PyObject *cls, *slave, *queue, *failure, *strings;
    PyObject *method[N_METHODS];
    double last_successful_time;
    int wants_to_terminate; /* do_step returned False (pythonfmu's meaning: Discard + Terminated) */
} Bridge;

typedef struct {
    uint32_t magic;
    PyObject *value; /* what _get_fmu_state returned */
    PyObject *bytes; /* its serialization, once asked for */
} StateBox;

/* ---------------------------------------------------------------- logging (pure C) */

static const char *status_category(fmi2Status s)
{
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int wanted(const Bridge *b, fmi2Status s, const char *category)
{
    size_t i;
    if (s != fmi2OK && s != fmi2Pending) return 1; /* Warning and worse: always */
    if (!b->logging_on) return 0;
    if (b->n_categories == 0) return 1;
    for (i = 0; i < b->n_categories; i++)
        if (!strcmp(b->categories[i], category) || !strcmp(b->categories[i], "logAll")) return 1;
    return 0;
}

/* The logger's message is a printf format: '%' is doubled, no arguments are passed (a host that
 * formats prints the text, one that does not still never reads a missing argument). */
static void emit(const Bridge *b, fmi2Status s, const char *category, const char *text)
{
    size_t n = 0, len;
    const char *p;
    char *format, *q;
    if (!b->logger) return;
    if (!category) category = status_category(s);
    if (!wanted(b, s, category)) return;
    for (p = text; *p; p++) n += *p == '%';
    if (n == 0) {
        b->logger(b->environment, b->name, s, category, text);
        return;
    }
    len = strlen(text);
    format = malloc(len + n + 1);
    if (!format) {
        b->logger(b->environment, b->name, s, category, "(message lost: out of memory)");
        return;
    }
    for (p = text, q = format; *p; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    b->logger(b->environment, b->name, s, category, format);
    free(format);
}

/* ---------------------------------------------------------------- logging (from Python) */

/* UTF-8 bytes of str(obj) in *keep (a new reference); NULL, error cleared, when that fails. */
static const char *utf8(PyObject *obj, PyObject **keep)
{
    PyObject *text = obj ? PyObject_Str(obj) : NULL;
    *keep = text ? PyUnicode_AsEncodedString(text, "utf-8", "backslashreplace") : NULL;
    Py_XDECREF(text);
    if (!*keep) {
        PyErr_Clear();
        return NULL;
    }
    return PyBytes_AsString(*keep);
}

/* Forward one pythonfmu LogMsg (status, category, msg). */
static void forward(const Bridge *b, PyObject *message)
{
    PyObject *status = PyObject_GetAttrString(message, "status");
    PyObject *category = PyObject_GetAttrString(message, "category");
    PyObject *msg = PyObject_GetAttrString(message, "msg");
    PyObject *keep_category = NULL, *keep_text = NULL;
    long s = status ? PyLong_AsLong(status) : -1;
    const char *category_text, *text;
    if (PyErr_Occurred() || s < fmi2OK || s > fmi2Pending) s = fmi2Warning; /* unreadable: still shown */
    PyErr_Clear();
    category_text = category && PyUnicode_Check(category) ? utf8(category, &keep_category) : NULL;
    text = utf8(msg, &keep_text);
    emit(b, (fmi2Status)s, category_text, text ? text : "(a log message that could not be read)");
    Py_XDECREF(keep_category);
    Py_XDECREF(keep_text);
    Py_XDECREF(status);
    Py_XDECREF(category);
    Py_XDECREF(msg);
}

/* Deliver and empty the model's log queue (pythonfmu's Fmi2Slave.log appends to it). */
static void drain(const Bridge *b)
{
    Py_ssize_t i, n;
    PyObject *messages;
    if (!b->queue) return;
    n = PyList_Size(b->queue);
    if (n <= 0) {
        if (n < 0) PyErr_Clear();
        return;
    }
    messages = PyList_GetSlice(b->queue, 0, n);
    if (!messages || PyList_SetSlice(b->queue, 0, n, NULL) < 0) {
        Py_XDECREF(messages);
        PyErr_Clear();
        return;
    }
    for (i = 0; i < n; i++) forward(b, PyList_GetItem(messages, i));
    Py_DECREF(messages);
}

/* Turn the pending Python exception into an FMI status and log lines; no error is left pending. */
static fmi2Status fail(const Bridge *b, const char *where)
{
    PyObject *type, *value, *trace, *description = NULL;
    PyObject *keep_message = NULL, *keep_trace = NULL;
    const char *message = NULL, *trace_text = NULL;
    long status = fmi2Error;
    int deliberate = 0, interrupted;

    PyErr_Fetch(&type, &value, &trace); /* first: no C-API call with an exception pending */
    if (!type) {
        emit(b, fmi2Error, NULL, where);
        return fmi2Error;
    }
    PyErr_NormalizeException(&type, &value, &trace);
    if (value && trace) PyException_SetTraceback(value, trace);
    interrupted = PyErr_GivenExceptionMatches(type, PyExc_KeyboardInterrupt);
    drain(b); /* what the model logged before it raised comes before the error */

    if (b->failure && value) description = PyObject_CallFunction(b->failure, "Os", value, where);
    PyErr_Clear(); /* the helper failed: fall back to the bare message below */
    if (description && PyTuple_Check(description) && PyTuple_Size(description) == 4) {
        status = PyLong_AsLong(PyTuple_GetItem(description, 0));
        PyErr_Clear();
        message = utf8(PyTuple_GetItem(description, 1), &keep_message);
        trace_text = utf8(PyTuple_GetItem(description, 2), &keep_trace);
        deliberate = PyObject_IsTrue(PyTuple_GetItem(description, 3)) == 1;
        if (status < fmi2Warning || status > fmi2Fatal) status = fmi2Error;
    } else if (value) {
        message = utf8(value, &keep_message); /* no helper (it failed to load): the bare message */
    }
    PyErr_Clear();
    if (!message) message = "an exception that could not be described";
    if (deliberate) {
        /* the model's own refusal: its message is for the user, the traceback for debugging */
        emit(b, (fmi2Status)status, NULL, message);
        if (trace_text) emit(b, fmi2OK, "logAll", trace_text);
    } else if (trace_text) {
        size_t m = strlen(message), t = strlen(trace_text);
        char *both = malloc(m + t + 2);
        if (both) {
            memcpy(both, message, m);
            both[m] = '\n';
            memcpy(both + m + 1, trace_text, t + 1);
        }
        emit(b, (fmi2Status)status, NULL, both ? both : message);
        free(both);
    } else {
        char line[512];
        snprintf(line, sizeof line, "%s: %s", where, message);
        emit(b, (fmi2Status)status, NULL, line);
    }
    Py_XDECREF(description);
    Py_XDECREF(keep_message);
    Py_XDECREF(keep_trace);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(trace);
    if (interrupted) PyErr_SetInterrupt(); /* hand Ctrl-C back to a Python host's main thread */
    return (fmi2Status)status;
}

/* A call's result: OK and its log, or the exception's status. Consumes `result`. */
static fmi2Status finish(const Bridge *b, PyObject *result, const char *where)
{
    if (!result) return fail(b, where);
    Py_DECREF(result);
    drain(b);
    return fmi2OK;
}

/* ---------------------------------------------------------------- entering a call */

/* Checks `c`, takes the GIL. fmi2OK: go on (release the GIL later); otherwise the answer. */
static fmi2Status admit(const Bridge *b, const char *where, int needs_model, PyGILState_STATE *gil)
{
    if (!b || b->magic != INSTANCE_MAGIC) return fmi2Error; /* no instance, no logger to tell */
    if (!Py_IsInitialized()) {
        emit(b, fmi2Fatal, NULL, "the Python interpreter has been finalized: no instance can run");
        return fmi2Fatal;
    }
    *gil = PyGILState_Ensure();
    if (needs_model && !b->slave) {
        char line[256];
        snprintf(line, sizeof line, "%s: no model instance (fmi2Reset failed): call fmi2Reset again or "
                 "fmi2FreeInstance", where);
        emit(b, fmi2Error, NULL, line);
        PyGILState_Release(*gil);
        return fmi2Error;
    }
    return fmi2OK;
}

#define BEGIN(c, where, needs_model)                                                       \
    Bridge *b = (Bridge *)(c);                                                            \
    PyGILState_STATE gil;                                                                 \
    {                                                                                     \
        fmi2Status refused_ = admit(b, (where), (needs_model), &gil);                     \
        if (refused_ != fmi2OK) return refused_;                                          \
    }
#define END(expression)                                                                   \
    do {                                                                                  \
        fmi2Status status_ = (expression);                                                \
        PyGILState_Release(gil);                                                          \
        return status_;                                                                   \
    } while (0)

/* *slot = value (both references owned), the old value released. */
static void replace(PyObject **slot, PyObject *value)
{
    PyObject *old = *slot;
    *slot = value;
    Py_XDECREF(old);
}

static PyObject *call0(const Bridge *b, enum Method m)
{
    return PyObject_CallMethodObjArgs(b->slave, b->method[m], NULL);
}

/* ---------------------------------------------------------------- creating the model */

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
        if (PyDict_SetItemString(modules, HELPER_NAME, module) == 0) {
            Py_DECREF(code);
            return module;
        }
    }
    Py_DECREF(code);
    Py_XDECREF(module);
    return NULL;
}

/* pythonfmu names the binary after the model identifier, which is the class name. */
static char *model_identifier(void)
{
    Dl_info info;
    const char *file, *slash;
    char *name, *dot;
    if (!dladdr((void *)&fmi2Instantiate, &info) || !info.dli_fname) return strdup("");
    file = info.dli_fname;
    slash = strrchr(file, '/');
    name = strdup(slash ? slash + 1 : file);
    if (name && (dot = strrchr(name, '.')) != NULL) *dot = '\0';
    return name;
}

/* Method names, the helper, the model class. 0 with a Python exception set. */
static int bind_model(Bridge *b)
{
    PyObject *helper, *identifier, *folder;
    char *id;
    int m;
    for (m = 0; m < N_METHODS; m++)
        if (!(b->method[m] = PyUnicode_InternFromString(METHOD_NAMES[m]))) return 0;
    if (!(helper = helper_module())) return 0;
    b->failure = PyObject_GetAttrString(helper, "failure");
    id = model_identifier();
    identifier = id ? PyUnicode_FromString(id) : NULL;
    free(id);
    folder = PyUnicode_DecodeFSDefault(b->resources); /* a path: any bytes, as the OS gives them */
    if (b->failure && identifier && folder)
        b->cls = PyObject_CallMethod(helper, "model_class", "OO", folder, identifier);
    Py_XDECREF(identifier);
    Py_XDECREF(folder);
    Py_DECREF(helper);
    return b->cls != NULL;
}

/* A new instance of the class (fmi2Instantiate, fmi2Reset); the old one is dropped on success. */
static int make_slave(Bridge *b)
{
    PyObject *args = PyTuple_New(0), *folder = PyUnicode_DecodeFSDefault(b->resources);
    PyObject *kwargs = NULL, *slave = NULL, *queue = NULL;
    /* the keywords pythonfmu's Fmi2Slave.__init__ reads */
    kwargs = args && folder ? Py_BuildValue("{s:s,s:O,s:O}", "instance_name", b->name, "resources", folder,
                                            "visible", b->visible ? Py_True : Py_False)
                            : NULL;
    Py_XDECREF(folder);
    if (kwargs) slave = PyObject_Call(b->cls, args, kwargs);
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (slave) queue = PyObject_CallMethodObjArgs(slave, b->method[M_LOG_QUEUE], NULL);
    if (queue && !PyList_Check(queue)) {
        PyErr_SetString(PyExc_TypeError, "_get_log_queue() must return a list");
        Py_CLEAR(queue);
    }
    if (!queue) {
        Py_XDECREF(slave);
        return 0;
    }
    replace(&b->slave, slave);
    replace(&b->queue, queue);
    return 1;
}

static void release_python(Bridge *b)
{
    int m;
    for (m = 0; m < N_METHODS; m++) Py_CLEAR(b->method[m]);
    Py_CLEAR(b->queue);
    Py_CLEAR(b->slave);
    Py_CLEAR(b->cls);
    Py_CLEAR(b->failure);
    Py_CLEAR(b->strings);
}

static void release_c(Bridge *b)
{
    size_t i;
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    free(b->name);
    free(b->resources);
    b->magic = 0;
    free(b);
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The folder of a resource location: file:///p, file:/p, file://localhost/p or a plain path,
 * percent-decoded, without a trailing slash. NULL for another host in the URI or no memory. */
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
    return path;
}

/* ---------------------------------------------------------------- FMI: inquiry, life cycle */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    PyGILState_STATE gil;
    int ok;
    Bridge *b = calloc(1, sizeof *b);
    (void)fmuGUID; /* pythonfmu checks no GUID either; the model description is the class's */
    if (!b) return NULL;
    b->magic = INSTANCE_MAGIC;
    b->logger = functions ? functions->logger : NULL;
    b->environment = functions ? functions->componentEnvironment : NULL;
    b->name = strdup(instanceName ? instanceName : "");
    b->visible = visible != fmi2False;
    b->logging_on = loggingOn != fmi2False;
    b->last_successful_time = NAN;
    if (!b->name) {
        release_c(b);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(b, fmi2Error, NULL, "fmi2Instantiate: this FMU supports co-simulation only");
        release_c(b);
        return NULL;
    }
    b->resources = fmuResourceLocation ? resources_path(fmuResourceLocation) : NULL;
    if (!b->resources) {
        emit(b, fmi2Error, NULL, "fmi2Instantiate: the resource location must be a local folder "
             "(file:///...): the model's Python code is there");
        release_c(b);
        return NULL;
    }
    pthread_once(&interpreter_once, start_interpreter);
    gil = PyGILState_Ensure();
    ok = bind_model(b) && make_slave(b);
    if (ok) drain(b);
    else (void)fail(b, "fmi2Instantiate");
    if (!ok) release_python(b);
    PyGILState_Release(gil);
    if (!ok) {
        release_c(b);
        return NULL;
    }
    return b;
}

void fmi2FreeInstance(fmi2Component c)
{
    Bridge *b = (Bridge *)c;
    if (!b || b->magic != INSTANCE_MAGIC) return;
    if (Py_IsInitialized()) { /* else the objects went with the interpreter */
        PyGILState_STATE gil = PyGILState_Ensure();
        drain(b);
        release_python(b);
        PyGILState_Release(gil);
    }
    release_c(b);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    size_t i, kept = 0;
    char **copy = NULL;
    BEGIN(c, "fmi2SetDebugLogging", 0)
    if (nCategories > 0 && categories) {
        copy = calloc(nCategories, sizeof *copy);
        for (i = 0; copy && i < nCategories; i++)
            if (categories[i] && (copy[kept] = strdup(categories[i])) != NULL) kept++;
    }
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    b->categories = copy;
    b->n_categories = kept;
    b->logging_on = loggingOn != fmi2False;
    END(fmi2OK);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    PyObject *start, *stop, *tol, *result = NULL;
    BEGIN(c, "fmi2SetupExperiment", 1)
    start = PyFloat_FromDouble(startTime);
    stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : (Py_INCREF(Py_None), Py_None);
    tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : (Py_INCREF(Py_None), Py_None);
    if (start && stop && tol)
        result = PyObject_CallMethodObjArgs(b->slave, b->method[M_SETUP], start, stop, tol, NULL);
    Py_XDECREF(start);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    b->last_successful_time = startTime;
    END(finish(b, result, "fmi2SetupExperiment"));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(c, "fmi2EnterInitializationMode", 1)
    END(finish(b, call0(b, M_ENTER_INIT), "fmi2EnterInitializationMode"));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN(c, "fmi2ExitInitializationMode", 1)
    END(finish(b, call0(b, M_EXIT_INIT), "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(c, "fmi2Terminate", 1)
    END(finish(b, call0(b, M_TERMINATE), "fmi2Terminate"));
}

/* pythonfmu's meaning of a reset: a new instance of the class (start values, no state survives). */
fmi2Status fmi2Reset(fmi2Component c)
{
    fmi2Status status = fmi2OK;
    BEGIN(c, "fmi2Reset", 0)
    Py_CLEAR(b->strings);
    b->wants_to_terminate = 0;
    b->last_successful_time = NAN;
    if (make_slave(b)) {
        drain(b);
    } else {
        status = fail(b, "fmi2Reset");
        Py_CLEAR(b->slave); /* the old instance is not what a reset promises; a new fmi2Reset may work */
        Py_CLEAR(b->queue);
    }
    END(status);
}

/* ---------------------------------------------------------------- FMI: variables */

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    size_t i;
    PyObject *list = PyList_New((Py_ssize_t)nvr);
    for (i = 0; list && i < nvr; i++) {
        PyObject *item = PyLong_FromUnsignedLong(vr[i]);
        if (!item || PyList_SetItem(list, (Py_ssize_t)i, item) < 0) Py_CLEAR(list);
    }
    return list;
}

static PyObject *to_python(enum Kind kind, const void *values, size_t i, fmi2ValueReference vr)
{
    fmi2String s;
    switch (kind) {
    case REAL: return PyFloat_FromDouble(((const fmi2Real *)values)[i]);
    case INTEGER: return PyLong_FromLong(((const fmi2Integer *)values)[i]);
    case BOOLEAN: return PyBool_FromLong(((const fmi2Boolean *)values)[i] != fmi2False);
    default:
        s = ((const fmi2String *)values)[i];
        if (s) return PyUnicode_DecodeUTF8(s, (Py_ssize_t)strlen(s), "strict");
        PyErr_Format(PyExc_ValueError, "fmi2SetString: the value for value reference %u is NULL", vr);
        return NULL;
    }
}

static fmi2Status set_values(fmi2Component c, enum Kind kind, enum Method method, const char *where,
                             const fmi2ValueReference vr[], size_t nvr, const void *values)
{
    size_t i;
    PyObject *vrs, *list, *result = NULL;
    BEGIN(c, where, 1)
    if (nvr == 0) END(fmi2OK);
    if (!vr || !values) {
        emit(b, fmi2Error, NULL, "fmi2Set*: NULL value references or values");
        END(fmi2Error);
    }
    vrs = vr_list(vr, nvr);
    list = vrs ? PyList_New((Py_ssize_t)nvr) : NULL;
    for (i = 0; list && i < nvr; i++) {
        PyObject *item = to_python(kind, values, i, vr[i]);
        if (!item || PyList_SetItem(list, (Py_ssize_t)i, item) < 0) Py_CLEAR(list);
    }
    if (list) result = PyObject_CallMethodObjArgs(b->slave, b->method[method], vrs, list, NULL);
    Py_XDECREF(vrs);
    Py_XDECREF(list);
    END(finish(b, result, where));
}

/* Store item i of a getter's answer into values[i]; 0 with a Python exception set. */
static int from_python(Bridge *b, enum Kind kind, PyObject *item, void *values, size_t i, PyObject *keep)
{
    long v;
    int truth;
    PyObject *text;
    switch (kind) {
    case REAL:
        ((fmi2Real *)values)[i] = PyFloat_AsDouble(item);
        return !PyErr_Occurred();
    case INTEGER:
        v = PyLong_AsLong(item);
        if (v == -1 && PyErr_Occurred()) return 0;
        if (v < INT_MIN || v > INT_MAX) {
            PyErr_Format(PyExc_OverflowError, "get_integer returned %ld, outside the 32-bit fmi2Integer", v);
            return 0;
        }
        ((fmi2Integer *)values)[i] = (fmi2Integer)v;
        return 1;
    case BOOLEAN:
        truth = PyObject_IsTrue(item);
        ((fmi2Boolean *)values)[i] = truth > 0 ? fmi2True : fmi2False;
        return truth >= 0;
    default:
        /* the pointers stay valid while b->strings holds the str objects: until the next
         * fmi2GetString, fmi2Reset or fmi2FreeInstance */
        (void)b;
        text = PyObject_Str(item);
        if (!text || PyList_Append(keep, text) < 0) {
            Py_XDECREF(text);
            return 0;
        }
        Py_DECREF(text);
        ((fmi2String *)values)[i] = PyUnicode_AsUTF8AndSize(text, NULL);
        return ((fmi2String *)values)[i] != NULL;
    }
}

static fmi2Status get_values(fmi2Component c, enum Kind kind, enum Method method, const char *where,
                             const fmi2ValueReference vr[], size_t nvr, void *values)
{
    size_t i;
    int ok = 1;
    PyObject *vrs, *result = NULL, *keep = NULL;
    BEGIN(c, where, 1)
    if (nvr == 0) END(fmi2OK);
    if (!vr || !values) {
        emit(b, fmi2Error, NULL, "fmi2Get*: NULL value references or values");
        END(fmi2Error);
    }
    vrs = vr_list(vr, nvr);
    if (vrs) result = PyObject_CallMethodObjArgs(b->slave, b->method[method], vrs, NULL);
    Py_XDECREF(vrs);
    if (!result) END(fail(b, where));
    if (PySequence_Size(result) != (Py_ssize_t)nvr) {
        if (!PyErr_Occurred())
            PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references",
                         METHOD_NAMES[method], PySequence_Size(result), nvr);
        ok = 0;
    }
    if (ok && kind == STRING && !(keep = PyList_New(0))) ok = 0;
    for (i = 0; ok && i < nvr; i++) {
        PyObject *item = PySequence_GetItem(result, (Py_ssize_t)i);
        ok = item && from_python(b, kind, item, values, i, keep);
        Py_XDECREF(item);
    }
    Py_DECREF(result);
    if (!ok) {
        Py_XDECREF(keep);
        END(fail(b, where));
    }
    if (keep) replace(&b->strings, keep);
    drain(b);
    END(fmi2OK);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, REAL, M_GET_REAL, "fmi2GetReal", vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_values(c, INTEGER, M_GET_INTEGER, "fmi2GetInteger", vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_values(c, BOOLEAN, M_GET_BOOLEAN, "fmi2GetBoolean", vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    return get_values(c, STRING, M_GET_STRING, "fmi2GetString", vr, nvr, (void *)value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return set_values(c, REAL, M_SET_REAL, "fmi2SetReal", vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_values(c, INTEGER, M_SET_INTEGER, "fmi2SetInteger", vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_values(c, BOOLEAN, M_SET_BOOLEAN, "fmi2SetBoolean", vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    return set_values(c, STRING, M_SET_STRING, "fmi2SetString", vr, nvr, (const void *)value);
}

/* ---------------------------------------------------------------- FMI: FMU state */

/* The box behind an FMUstate handle, or NULL (logged) when the handle is not one of ours. */
static StateBox *box_of(const Bridge *b, fmi2FMUstate state, const char *where)
{
    StateBox *box = (StateBox *)state;
    if (box && box->magic == STATE_MAGIC) return box;
    {
        char line[160];
        snprintf(line, sizeof line, "%s: not an FMU state of this FMU (NULL or already freed)", where);
        emit(b, fmi2Error, NULL, line);
    }
    return NULL;
}

/* Put `value` (a new reference) into *state: the existing box (FMI: overwritten) or a new one. */
static fmi2Status store_state(const Bridge *b, PyObject *value, fmi2FMUstate *state, const char *where)
{
    StateBox *box = *state ? box_of(b, *state, where) : calloc(1, sizeof(StateBox));
    if (!box) {
        Py_DECREF(value);
        if (!*state) emit(b, fmi2Error, NULL, "out of memory for an FMU state");
        return fmi2Error;
    }
    box->magic = STATE_MAGIC;
    replace(&box->value, value);
    Py_CLEAR(box->bytes);
    *state = box;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    PyObject *value;
    BEGIN(c, "fmi2GetFMUstate", 1)
    if (!FMUstate) END(fmi2Error);
    value = call0(b, M_GET_STATE);
    if (!value) END(fail(b, "fmi2GetFMUstate"));
    drain(b);
    END(store_state(b, value, FMUstate, "fmi2GetFMUstate"));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    StateBox *box;
    BEGIN(c, "fmi2SetFMUstate", 1)
    if (!(box = box_of(b, FMUstate, "fmi2SetFMUstate"))) END(fmi2Error);
    END(finish(b, PyObject_CallMethodObjArgs(b->slave, b->method[M_SET_STATE], box->value, NULL),
               "fmi2SetFMUstate"));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    StateBox *box;
    BEGIN(c, "fmi2FreeFMUstate", 0)
    if (!FMUstate || !*FMUstate) END(fmi2OK);
    if (!(box = box_of(b, *FMUstate, "fmi2FreeFMUstate"))) END(fmi2Error);
    Py_CLEAR(box->value);
    Py_CLEAR(box->bytes);
    box->magic = 0;
    free(box);
    *FMUstate = NULL;
    END(fmi2OK);
}

/* The box's serialization, computed once (fmi2SerializedFMUstateSize, then fmi2SerializeFMUstate). */
static PyObject *state_bytes(const Bridge *b, StateBox *box)
{
    PyObject *owner = b->slave ? b->slave : b->cls, *result;
    if (box->bytes) return box->bytes;
    result = PyObject_CallMethodObjArgs(owner, b->method[M_STATE_TO_BYTES], box->value, NULL);
    if (result) {
        box->bytes = PyBytes_FromObject(result); /* bytes, bytearray, memoryview */
        Py_DECREF(result);
    }
    return box->bytes;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    StateBox *box;
    PyObject *bytes;
    BEGIN(c, "fmi2SerializedFMUstateSize", 0)
    if (!size || !(box = box_of(b, FMUstate, "fmi2SerializedFMUstateSize"))) END(fmi2Error);
    if (!(bytes = state_bytes(b, box))) END(fail(b, "fmi2SerializedFMUstateSize"));
    *size = (size_t)PyBytes_Size(bytes);
    drain(b);
    END(fmi2OK);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    StateBox *box;
    PyObject *bytes;
    char *data;
    Py_ssize_t n;
    BEGIN(c, "fmi2SerializeFMUstate", 0)
    if (!(box = box_of(b, FMUstate, "fmi2SerializeFMUstate"))) END(fmi2Error);
    if (!(bytes = state_bytes(b, box)) || PyBytes_AsStringAndSize(bytes, &data, &n) < 0)
        END(fail(b, "fmi2SerializeFMUstate"));
    if (!serializedState || (size_t)n > size) {
        char line[160];
        snprintf(line, sizeof line, "fmi2SerializeFMUstate: a buffer of %zu bytes is too small for the "
                 "%zd-byte state (fmi2SerializedFMUstateSize)", serializedState ? size : 0, n);
        emit(b, fmi2Error, NULL, line);
        END(fmi2Error);
    }
    memcpy(serializedState, data, (size_t)n);
    drain(b);
    END(fmi2OK);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    PyObject *bytes, *value = NULL, *owner;
    BEGIN(c, "fmi2DeSerializeFMUstate", 0)
    if (!FMUstate || (!serializedState && size > 0)) END(fmi2Error);
    owner = b->slave ? b->slave : b->cls;
    bytes = PyBytes_FromStringAndSize(serializedState, (Py_ssize_t)size);
    if (bytes) value = PyObject_CallMethodObjArgs(owner, b->method[M_STATE_FROM_BYTES], bytes, NULL);
    Py_XDECREF(bytes);
    if (!value) END(fail(b, "fmi2DeSerializeFMUstate"));
    drain(b);
    END(store_state(b, value, FMUstate, "fmi2DeSerializeFMUstate"));
}

/* ---------------------------------------------------------------- FMI: co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    PyObject *t, *h, *result = NULL;
    int done;
    BEGIN(c, "fmi2DoStep", 1)
    (void)noSetFMUStatePriorToCurrentPoint; /* pythonfmu's do_step(current_time, step_size) */
    t = PyFloat_FromDouble(currentCommunicationPoint);
    h = PyFloat_FromDouble(communicationStepSize);
    if (t && h) result = PyObject_CallMethodObjArgs(b->slave, b->method[M_DO_STEP], t, h, NULL);
    Py_XDECREF(t);
    Py_XDECREF(h);
    if (!result) END(fail(b, "fmi2DoStep"));
    done = PyObject_IsTrue(result);
    Py_DECREF(result);
    if (done < 0) END(fail(b, "fmi2DoStep"));
    drain(b);
    if (done) {
        b->last_successful_time = currentCommunicationPoint + communicationStepSize;
        END(fmi2OK);
    }
    /* do_step returned False: pythonfmu's contract, the step not done and the model asking to stop */
    b->last_successful_time = currentCommunicationPoint;
    b->wants_to_terminate = 1;
    END(fmi2Discard);
}

static fmi2Status unsupported(fmi2Component c, const char *what, fmi2Status answer)
{
    BEGIN(c, what, 0)
    {
        char line[200];
        snprintf(line, sizeof line, "%s is not supported by this FMU", what);
        emit(b, answer, NULL, line);
    }
    END(answer);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep (doStep never returns fmi2Pending)", fmi2Error);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)", fmi2Error);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)", fmi2Error);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative (providesDirectionalDerivative is false)", fmi2Error);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStatus (no asynchronous doStep)", fmi2Discard);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Bridge *b = (Bridge *)c;
    if (s == fmi2LastSuccessfulTime && value && b && b->magic == INSTANCE_MAGIC) {
        *value = b->last_successful_time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus of a kind other than fmi2LastSuccessfulTime", fmi2Discard);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetIntegerStatus", fmi2Discard);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Bridge *b = (Bridge *)c;
    if (s == fmi2Terminated && value && b && b->magic == INSTANCE_MAGIC) {
        *value = b->wants_to_terminate ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetBooleanStatus of a kind other than fmi2Terminated", fmi2Discard);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStringStatus", fmi2Discard);
}
