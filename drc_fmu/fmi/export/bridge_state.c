/* bridge_state.c - FMI: FMU state, doStep, status inquiries, the functions this FMU does not support. */
#include "bridge.h"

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
