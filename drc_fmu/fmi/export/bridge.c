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
 * The files: bridge.h lists them. Built by drc_fmu.fmi.export (cc -std=c99, Py_LIMITED_API 3.10,
 * the FMI headers of FMPy), linked -z nodelete with the build interpreter's libpython as an
 * auxiliary dependency: see link_flags().
 */
#include "bridge.h"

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
    start_python();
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

