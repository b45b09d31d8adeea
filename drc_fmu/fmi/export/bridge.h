/*
 * bridge.h - what the files of the FMU binary share (bridge.c states the design).
 *
 * bridge.c        FMI: life cycle and variables
 * bridge_state.c  FMI: FMU state, doStep, status inquiries, the unsupported functions
 * bridge_log.c    the host's logger, the model's log queue, Python exceptions as FMI statuses
 * bridge_model.c  the interpreter, finding and creating the model class, the resource location
 *
 * Everything here is internal: the library is compiled -fvisibility=hidden, only the fmi2*
 * functions (FMI2_Export in fmi2Functions.h) are exported.
 */
#ifndef DRC_FMI2_BRIDGE_H
#define DRC_FMI2_BRIDGE_H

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

enum Method {
    M_SETUP, M_ENTER_INIT, M_EXIT_INIT, M_DO_STEP, M_TERMINATE, M_LOG_QUEUE,
    M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING,
    M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_SET_STRING,
    M_GET_STATE, M_SET_STATE, M_STATE_TO_BYTES, M_STATE_FROM_BYTES, N_METHODS
};

extern const char *const METHOD_NAMES[N_METHODS];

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

/* bridge_log.c */
void emit(const Bridge *b, fmi2Status s, const char *category, const char *text);
void drain(const Bridge *b);
fmi2Status fail(const Bridge *b, const char *where);
fmi2Status finish(const Bridge *b, PyObject *result, const char *where);
fmi2Status admit(const Bridge *b, const char *where, int needs_model, PyGILState_STATE *gil);
void replace(PyObject **slot, PyObject *value);
PyObject *call0(const Bridge *b, enum Method m);

/* bridge_model.c */
void start_python(void);
int bind_model(Bridge *b);
int make_slave(Bridge *b);
void release_python(Bridge *b);
void release_c(Bridge *b);
char *resources_path(const char *uri);

/* Every FMI function with an instance: BEGIN checks it and takes the GIL (or returns the refusal),
 * END(status) releases the GIL and returns. */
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


#endif
