/* bridge_log.c - the host's logger, the model's log queue, Python exceptions as FMI statuses. */
#include "bridge.h"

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
void emit(const Bridge *b, fmi2Status s, const char *category, const char *text)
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
void drain(const Bridge *b)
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
fmi2Status fail(const Bridge *b, const char *where)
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
fmi2Status finish(const Bridge *b, PyObject *result, const char *where)
{
    if (!result) return fail(b, where);
    Py_DECREF(result);
    drain(b);
    return fmi2OK;
}

/* ---------------------------------------------------------------- entering a call */

/* Checks `c`, takes the GIL. fmi2OK: go on (release the GIL later); otherwise the answer. */
fmi2Status admit(const Bridge *b, const char *where, int needs_model, PyGILState_STATE *gil)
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

/* *slot = value (both references owned), the old value released. */
void replace(PyObject **slot, PyObject *value)
{
    PyObject *old = *slot;
    *slot = value;
    Py_XDECREF(old);
}

PyObject *call0(const Bridge *b, enum Method m)
{
    return PyObject_CallMethodObjArgs(b->slave, b->method[m], NULL);
}

