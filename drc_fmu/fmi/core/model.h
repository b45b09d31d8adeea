/* The contract between the FMI 2.0 co-simulation core (fmi2_core.c) and a model backend.
 *
 * The core owns everything FMI prescribes: the phases, argument checks, the communication-time
 * check, the logger, the variable table and its range checks, the FMU state box (header, checksum,
 * validation) and the GUID check. A backend owns the maths: it turns the variable values into a
 * model at fmi2ExitInitializationMode, advances it in fmi2DoStep and saves / restores / validates
 * the part of an FMU state that is not a variable value. Two backends exist: the DRC law
 * (drc_fmu/fmi/drc/model.c) and a Python model class (drc_fmu/fmi/python/model.c).
 *
 * Every value lives in one array of doubles indexed by value reference (Integers and Booleans as
 * exact doubles, a String as the index of its choice), described by the generated fmu_config.h:
 *
 *   FMU_MODEL_IDENTIFIER, FMU_GUID, FMU_NVARS
 *   FMU_VARIABLES(X): X(vr, name, type, causality, start, low, high, flags, range in words, choices)
 *   FMU_CHOICES: the choice lists of the String variables, one array of names per list
 */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "fmu_config.h"
#include "fmi2Functions.h"

enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN, FMU_STRING };
enum { FMU_INPUT, FMU_OUTPUT, FMU_PARAMETER };
enum { FMU_HAS_LOW = 1, FMU_HAS_HIGH = 2, FMU_LOW_OPEN = 4, FMU_HIGH_OPEN = 8 };

/* Phases (bit flags, so that a set of allowed phases is a mask). */
enum { PH_INSTANTIATED = 1, PH_INIT = 2, PH_STEP = 4, PH_TERMINATED = 8, PH_ERROR = 16 };

typedef struct {
    const char *name;
    int type, causality;
    double start, low, high;
    int flags;
    const char *range;      /* the allowed values in words, as the Python messages say them */
    int choices;            /* String: index into FMU_CHOICE_LISTS; else -1 */
} FmuVariable;

extern const FmuVariable FMU_VARS[FMU_NVARS];

/* The part of an FMU state that the core owns and validates. */
typedef struct {
    int phase;
    double time;            /* s: the next communication point expected */
    double start_time;      /* s */
    double value[FMU_NVARS];
} FmuCore;

typedef struct {
    FmuCore s;
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    void *model;            /* the backend's data (model_new) */
    int discarded;          /* the last fmi2DoStep returned fmi2Discard (the model asked to stop) */
    char msg[1024];         /* a backend writes its refusal here and returns nonzero */
} FmuInstance;

/* ---- provided by the core, for backends ---- */

/* Log at status OK (only with loggingOn) or worse (always); `text` is passed as an argument of a
 * "%s" format, never as the format. */
void fmu_log(const FmuInstance *fmu, fmi2Status status, const char *category, const char *text);
/* The shortest of %.15g / %.17g that reads back as x. */
const char *fmu_num(char buf[32], double x);
/* Why value x is not allowed for variable vr by the table's rules, or NULL. */
const char *fmu_rejection(int vr, double x);

/* ---- provided by a backend ---- */

/* Create the backend's data for a new instance (fmu->model); 0, or 1 with fmu->msg. `resources` is
 * the resource location as the host gave it (may be NULL). */
int model_new(FmuInstance *fmu, const char *resources);
/* Release fmu->model (also called after a failed model_new). */
void model_free(FmuInstance *fmu);
/* fmi2Reset: forget the model; the core has restored the start values. 0, or 1 with fmu->msg. */
int model_reset(FmuInstance *fmu);
/* fmi2ExitInitializationMode: build the model from the values, check the cross-parameter rules,
 * write the initial outputs into the values. 0, or 1 with fmu->msg. */
int model_initialize(FmuInstance *fmu);
/* fmi2GetReal in initialization mode: the outputs the parameters set so far give (may do nothing). */
void model_preview(FmuInstance *fmu);
/* fmi2DoStep from t by h (both checked by the core): inputs from the values, outputs into them.
 * 0; 1 with fmu->msg and the model unchanged (fmi2Error); or MODEL_DISCARD with fmu->msg: the
 * step was not taken and the model asks to end the run (fmi2Discard, fmi2Terminated true). */
#define MODEL_DISCARD 2
int model_step(FmuInstance *fmu, double t, double h);

/* FMU state: the backend's part (the payload) after the core's. model_state_size prepares the
 * payload and returns its size in bytes (0 with fmu->msg when it cannot); model_state_write copies
 * the prepared payload to `to`. model_state_problem says why a payload (with its core part) cannot
 * be used, or NULL; it runs no model code. model_state_restore applies a payload that passed it:
 * 0, or 1 with fmu->msg and nothing changed. */
size_t model_state_size(FmuInstance *fmu);
void model_state_write(FmuInstance *fmu, void *to);
const char *model_state_problem(const FmuInstance *fmu, const FmuCore *core, const void *payload, size_t size);
int model_state_restore(FmuInstance *fmu, const FmuCore *core, const void *payload, size_t size);

#endif
