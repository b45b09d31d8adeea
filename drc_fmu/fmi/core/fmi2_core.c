/* FMI 2.0 co-simulation, once for every FMU of the project: the FMI rules, no maths.
 *
 * The model is a backend (model.h): the DRC law (drc/model.c) or a Python model class
 * (python/model.c). The variable table (value references, names, types, causalities, start
 * values, ranges) is the X-macro FMU_VARIABLES of the generated fmu_config.h, written by
 * drc_fmu/fmi/description.py from the parameter declarations: the one home of every name and
 * range. Every value is stored in one array indexed by value reference.
 *
 * Rules (docs/fmi.md): a bad value in fmi2Set* (NaN, inf, out of range, unknown choice, wrong
 * type or causality), a call out of order, a zero or negative step and a communication point that
 * is not the FMU's time return fmi2Error and log the reason (variable, value, allowed range); the
 * instance then accepts only getters, fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance, as FMI 2.0
 * prescribes after fmi2Error. An FMU state is the core's part (phase, time, values) and the
 * backend's payload behind one header with an FNV-1a checksum; a state from outside (a serialized
 * one) is validated field by field before it is used. No global mutable data: any number of
 * instances per process.
 *
 * Length: the whole FMI 2.0 co-simulation API (33 functions, each a few lines of checks) in one
 * file, as the Reference FMUs have it.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

/* ------------------------------------------------------------ variable table */
#define FMU_ROW(vr, name, type, causality, start, low, high, flags, range, choices) \
    { name, type, causality, start, low, high, flags, range, choices },
const FmuVariable FMU_VARS[FMU_NVARS] = { FMU_VARIABLES(FMU_ROW) };
#undef FMU_ROW

#if FMU_NCHOICE_LISTS
static const char *const *const CHOICES[FMU_NCHOICE_LISTS] = FMU_CHOICE_LISTS;
static const int CHOICE_COUNT[FMU_NCHOICE_LISTS] = FMU_CHOICE_COUNTS;
#endif

static const char *const TYPE_NAMES[] = { "Real", "Integer", "Boolean", "String" };

static int count_of_type(int type)
{
    int vr, n = 0;
    for (vr = 0; vr < FMU_NVARS; vr++)
        n += FMU_VARS[vr].type == type;
    return n;
}

/* --------------------------------------------------------------- messages */
#define PH_ANY (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

/* A communication point may differ from the FMU's own time by this much [s] (times 1 + |t|): the
 * master's t0 + k h and t_k + h differ by round-off, a step of its own is never that small. */
#define TIME_TOLERANCE 1e-9

#define STATE_MAGIC 0x464D5533u  /* "FMU3": header, core part, backend payload */

typedef struct {                 /* an FMU state: this header, an FmuCore, then the payload */
    uint32_t magic;
    uint32_t size;               /* bytes, header included */
    uint64_t checksum;           /* FNV-1a 64 over everything after the header */
} StateHeader;

static uint64_t fnv1a(const void *data, size_t size)
{
    const unsigned char *byte = (const unsigned char *)data;
    uint64_t hash = 14695981039346656037ull;
    size_t i;
    for (i = 0; i < size; i++) {
        hash ^= byte[i];
        hash *= 1099511628211ull;
    }
    return hash;
}

static const char *phase_name(int phase)
{
    switch (phase) {
    case PH_INSTANTIATED: return "instantiated";
    case PH_INIT: return "initialization mode";
    case PH_STEP: return "step mode";
    case PH_TERMINATED: return "terminated";
    default: return "error (after fmi2Error: call fmi2Reset or fmi2SetFMUstate)";
    }
}

void fmu_log(const FmuInstance *fmu, fmi2Status status, const char *category, const char *text)
{
    char format[2400];
    const char *p;
    size_t n = 0;
    if (!fmu->cb.logger || (status == fmi2OK && !fmu->logging_on))
        return;
    /* FMI 2.0 makes the message a printf format, and hosts differ: some format it (FMPy's logger
     * proxy, libcosim), some print it as it is (FMPy's default logger). With every '%' doubled and
     * no argument passed, both show the text, and neither reads an argument that is not there
     * (the text may quote a user's string). */
    for (p = text; *p && n + 2 < sizeof format; p++) {
        format[n++] = *p;
        if (*p == '%')
            format[n++] = '%';
    }
    format[n] = '\0';
    fmu->cb.logger(fmu->cb.componentEnvironment, fmu->name, status, category, format);
}

static void log_status(const FmuInstance *fmu, fmi2Status status, const char *category, const char *fmt, ...)
{
    char text[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    fmu_log(fmu, status, category, text);
}

/* fmi2Error: the instance accepts only getters, SetFMUstate, Reset and Free afterwards. */
static fmi2Status fail(FmuInstance *fmu, const char *function, const char *fmt, ...)
{
    char text[1100];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    fmu->s.phase = PH_ERROR;
    log_status(fmu, fmi2Error, "logStatusError", "%s: %s", function, text);
    return fmi2Error;
}

const char *fmu_num(char buf[32], double x)
{
    snprintf(buf, 32, "%.15g", x);
    if (strtod(buf, NULL) != x)
        snprintf(buf, 32, "%.17g", x);
    return buf;
}

static int allowed(FmuInstance *fmu, int phases, const char *function)
{
    if (fmu->s.phase & phases)
        return 1;
    fail(fmu, function, "not allowed in phase %s", phase_name(fmu->s.phase));
    return 0;
}

#define BEGIN(c, phases, function) \
    FmuInstance *fmu = (FmuInstance *)(c); \
    if (!fmu) return fmi2Error; \
    if (!allowed(fmu, phases, function)) return fmi2Error;

static void set_defaults(FmuCore *s)
{
    int vr;
    memset(s, 0, sizeof *s);
    for (vr = 0; vr < FMU_NVARS; vr++)
        s->value[vr] = FMU_VARS[vr].start;
    s->phase = PH_INSTANTIATED;
}

const char *fmu_rejection(int vr, double x)
{
    const FmuVariable *var = &FMU_VARS[vr];
    if (!isfinite(x))
        return var->flags & (FMU_HAS_LOW | FMU_HAS_HIGH) ? "must be a finite number in" : "must be a finite number";
    if (var->type == FMU_INTEGER && x != floor(x))
        return "must be an integer in";
    if ((var->flags & FMU_HAS_LOW) && (x < var->low || ((var->flags & FMU_LOW_OPEN) && x == var->low)))
        return "must be in";
    if ((var->flags & FMU_HAS_HIGH) && (x > var->high || ((var->flags & FMU_HIGH_OPEN) && x == var->high)))
        return "must be in";
    return NULL;
}

/* Common checks of a setter: vr, type, causality, phase. */
static int settable(FmuInstance *fmu, const char *function, fmi2ValueReference vr, int type)
{
    if (vr >= FMU_NVARS) {
        fail(fmu, function, "no variable has value reference %u (this FMU has 0..%d)", (unsigned)vr, FMU_NVARS - 1);
        return 0;
    }
    if (FMU_VARS[vr].type != type) {
        fail(fmu, function, "%s is a%s %s, not a%s %s", FMU_VARS[vr].name,
             FMU_VARS[vr].type == FMU_INTEGER ? "n" : "", TYPE_NAMES[FMU_VARS[vr].type],
             type == FMU_INTEGER ? "n" : "", TYPE_NAMES[type]);
        return 0;
    }
    if (FMU_VARS[vr].causality == FMU_OUTPUT) {
        fail(fmu, function, "%s is an output: it cannot be set", FMU_VARS[vr].name);
        return 0;
    }
    if (FMU_VARS[vr].causality == FMU_PARAMETER && !(fmu->s.phase & (PH_INSTANTIATED | PH_INIT))) {
        fail(fmu, function, "%s is a fixed parameter: set it before fmi2ExitInitializationMode "
             "(or after fmi2Reset)", FMU_VARS[vr].name);
        return 0;
    }
    return 1;
}

static int gettable(FmuInstance *fmu, const char *function, fmi2ValueReference vr, int type)
{
    if (vr >= FMU_NVARS || FMU_VARS[vr].type != type) {
        fail(fmu, function, "value reference %u is not a variable of this type", (unsigned)vr);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------- FMI 2.0 functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    FmuInstance *fmu;
    const char *name = instanceName ? instanceName : FMU_MODEL_NAME;
    (void)visible;
    if (!functions)
        return NULL;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              fmuType != fmi2CoSimulation
                                  ? "fmi2Instantiate: this FMU supports co-simulation only"
                                  : "fmi2Instantiate: GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    fmu = (FmuInstance *)calloc(1, sizeof *fmu);
    if (!fmu)
        return NULL;
    fmu->name = (char *)malloc(strlen(name) + 1);
    if (!fmu->name) {
        free(fmu);
        return NULL;
    }
    strcpy(fmu->name, name);
    fmu->cb = *functions;
    fmu->logging_on = loggingOn != 0;
    set_defaults(&fmu->s);
    if (model_new(fmu, fmuResourceLocation)) {
        log_status(fmu, fmi2Error, "logStatusError", "fmi2Instantiate: %s", fmu->msg);
        model_free(fmu);
        free(fmu->name);
        free(fmu);
        return NULL;
    }
    return fmu;
}

void fmi2FreeInstance(fmi2Component c)
{
    FmuInstance *fmu = (FmuInstance *)c;
    if (!fmu)
        return;
    model_free(fmu);
    free(fmu->name);
    free(fmu);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN(c, PH_ANY, "fmi2SetDebugLogging")
    (void)nCategories;
    (void)categories;
    fmu->logging_on = loggingOn != 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN(c, PH_INSTANTIATED, "fmi2SetupExperiment")
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!isfinite(startTime)) {
        char a[32];
        return fail(fmu, "fmi2SetupExperiment", "startTime = %s s must be finite", fmu_num(a, startTime));
    }
    fmu->s.start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(c, PH_INSTANTIATED, "fmi2EnterInitializationMode")
    fmu->s.phase = PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN(c, PH_INIT, "fmi2ExitInitializationMode")
    if (model_initialize(fmu))
        return fail(fmu, "fmi2ExitInitializationMode", "%s", fmu->msg);
    fmu->s.time = fmu->s.start_time;
    fmu->s.phase = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(c, PH_STEP, "fmi2Terminate")
    fmu->s.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(c, PH_ANY, "fmi2Reset")
    set_defaults(&fmu->s);
    fmu->discarded = 0;
    if (model_reset(fmu))
        return fail(fmu, "fmi2Reset", "%s", fmu->msg);
    return fmi2OK;
}

/* ---------------------------------------------------------------- getters */
#define GETTABLE (PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

#define GET_VALUES(function, TYPE, convert) \
    size_t i; \
    BEGIN(c, GETTABLE, function) \
    if (nvr && (!vr || !value)) \
        return fail(fmu, function, "vr and value must not be NULL"); \
    for (i = 0; i < nvr; i++) { \
        if (!gettable(fmu, function, vr[i], TYPE)) \
            return fmi2Error; \
        value[i] = convert(fmu->s.value[vr[i]]); \
    } \
    return fmi2OK;

#define AS_REAL(x) (x)
#define AS_INTEGER(x) ((fmi2Integer)(x))
#define AS_BOOLEAN(x) ((x) != 0.0)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FmuInstance *in = (FmuInstance *)c;
    if (in && in->s.phase == PH_INIT && nvr && vr && value)
        model_preview(in);
    {
        GET_VALUES("fmi2GetReal", FMU_REAL, AS_REAL)
    }
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    if (count_of_type(FMU_INTEGER) == 0) {
        BEGIN(c, GETTABLE, "fmi2GetInteger")
        (void)vr;
        (void)value;
        return nvr ? fail(fmu, "fmi2GetInteger", "this FMU has no Integer variables") : fmi2OK;
    } else {
        GET_VALUES("fmi2GetInteger", FMU_INTEGER, AS_INTEGER)
    }
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    GET_VALUES("fmi2GetBoolean", FMU_BOOLEAN, AS_BOOLEAN)
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    size_t i;
    BEGIN(c, GETTABLE, "fmi2GetString")
    if (nvr && (!vr || !value))
        return fail(fmu, "fmi2GetString", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!gettable(fmu, "fmi2GetString", vr[i], FMU_STRING))
            return fmi2Error;
#if FMU_NCHOICE_LISTS
        value[i] = CHOICES[FMU_VARS[vr[i]].choices][(int)fmu->s.value[vr[i]]];
#endif
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- setters */
#define SETTABLE (PH_INSTANTIATED | PH_INIT | PH_STEP)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    size_t i;
    BEGIN(c, SETTABLE, "fmi2SetReal")
    if (nvr && (!vr || !value))
        return fail(fmu, "fmi2SetReal", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        const char *why;
        char text[32];
        if (!settable(fmu, "fmi2SetReal", vr[i], FMU_REAL))
            return fmi2Error;
        why = fmu_rejection((int)vr[i], value[i]);
        if (why)
            return fail(fmu, "fmi2SetReal", "%s = %s rejected: %s %s", FMU_VARS[vr[i]].name,
                        fmu_num(text, value[i]), why, FMU_VARS[vr[i]].range);
        fmu->s.value[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    size_t i;
    BEGIN(c, SETTABLE, "fmi2SetInteger")
    if (count_of_type(FMU_INTEGER) == 0 && nvr)
        return fail(fmu, "fmi2SetInteger", "this FMU has no Integer variables (value reference %u)",
                    vr ? (unsigned)vr[0] : 0u);
    if (nvr && (!vr || !value))
        return fail(fmu, "fmi2SetInteger", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        const char *why;
        if (!settable(fmu, "fmi2SetInteger", vr[i], FMU_INTEGER))
            return fmi2Error;
        why = fmu_rejection((int)vr[i], (double)value[i]);
        if (why)
            return fail(fmu, "fmi2SetInteger", "%s = %d rejected: %s %s", FMU_VARS[vr[i]].name,
                        (int)value[i], why, FMU_VARS[vr[i]].range);
        fmu->s.value[vr[i]] = (double)value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    size_t i;
    BEGIN(c, SETTABLE, "fmi2SetBoolean")
    if (nvr && (!vr || !value))
        return fail(fmu, "fmi2SetBoolean", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!settable(fmu, "fmi2SetBoolean", vr[i], FMU_BOOLEAN))
            return fmi2Error;
        fmu->s.value[vr[i]] = value[i] ? 1.0 : 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    size_t i;
    int k = 0, list;
    BEGIN(c, SETTABLE, "fmi2SetString")
    if (nvr && (!vr || !value))
        return fail(fmu, "fmi2SetString", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!settable(fmu, "fmi2SetString", vr[i], FMU_STRING))
            return fmi2Error;
        list = FMU_VARS[vr[i]].choices;
        (void)list;
#if FMU_NCHOICE_LISTS
        for (k = 0; k < CHOICE_COUNT[list]; k++)
            if (value[i] && strcmp(value[i], CHOICES[list][k]) == 0)
                break;
        if (k == CHOICE_COUNT[list])
#endif
            return fail(fmu, "fmi2SetString", "%s = '%.100s' rejected: must be %s", FMU_VARS[vr[i]].name,
                        value[i] ? value[i] : "(null)", FMU_VARS[vr[i]].range);
        fmu->s.value[vr[i]] = (double)k;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ step */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    double t = currentCommunicationPoint, h = communicationStepSize;
    char a[32], b[32];
    BEGIN(c, PH_STEP, "fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(h > 0.0) || !isfinite(h))
        return fail(fmu, "fmi2DoStep", "communicationStepSize = %s s rejected: must be a finite number "
                    "in (0, inf)", fmu_num(a, h));
    /* contiguous steps: the master's t_k = t0 + k h and the FMU's t_k-1 + h differ by round-off */
    if (!isfinite(t) || fabs(t - fmu->s.time) > TIME_TOLERANCE * (1.0 + fabs(fmu->s.time)))
        return fail(fmu, "fmi2DoStep", "currentCommunicationPoint = %s s rejected: the FMU is at "
                    "t = %s s (%s); restore an earlier state with fmi2SetFMUstate to go back",
                    fmu_num(a, t), fmu_num(b, fmu->s.time),
                    t < fmu->s.time ? "time must not go backwards" : "steps must be contiguous");
    /* a step that fails changes nothing (the backend restores its model) */
    switch (model_step(fmu, t, h)) {
    case 0:
        fmu->s.time = t + h;
        return fmi2OK;
    case MODEL_DISCARD:
        fmu->discarded = 1;
        log_status(fmu, fmi2Discard, "logStatusDiscard", "fmi2DoStep: %s", fmu->msg);
        return fmi2Discard;
    default:
        return fail(fmu, "fmi2DoStep", "%s", fmu->msg);
    }
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    BEGIN(c, PH_ANY, "fmi2CancelStep")
    return fail(fmu, "fmi2CancelStep", "fmi2DoStep always completes synchronously: nothing to cancel");
}

static fmi2Status no_status(fmi2Component c, const char *function)
{
    BEGIN(c, PH_ANY, function)
    log_status(fmu, fmi2Discard, "logStatusError", "%s: fmi2DoStep never returns fmi2Pending: no "
               "asynchronous status to report", function);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStatus");
}

/* After an fmi2Discard (a model that asked to end the run): the time of the last step taken, and
 * fmi2Terminated true, as FMI 2.0 has a master ask. */
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    FmuInstance *fmu = (FmuInstance *)c;
    if (fmu && fmu->discarded && s == fmi2LastSuccessfulTime && value) {
        *value = fmu->s.time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    FmuInstance *fmu = (FmuInstance *)c;
    if (fmu && fmu->discarded && s == fmi2Terminated && value) {
        *value = fmi2True;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStringStatus");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    BEGIN(c, PH_ANY, "fmi2SetRealInputDerivatives")
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(fmu, "fmi2SetRealInputDerivatives", "not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    BEGIN(c, PH_ANY, "fmi2GetRealOutputDerivatives")
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(fmu, "fmi2GetRealOutputDerivatives", "not supported (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    BEGIN(c, PH_ANY, "fmi2GetDirectionalDerivative")
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return fail(fmu, "fmi2GetDirectionalDerivative", "not supported (providesDirectionalDerivative = false)");
}

/* -------------------------------------------------------------- FMU state */
#define CORE_AT(header) ((FmuCore *)((unsigned char *)(header) + sizeof(StateHeader)))
#define PAYLOAD_AT(header) ((unsigned char *)(header) + sizeof(StateHeader) + sizeof(FmuCore))
#define FIXED_SIZE (sizeof(StateHeader) + sizeof(FmuCore))

/* Why the core's part of a state cannot be used, or NULL: the values by the table's rules (as
 * fmi2Set* checks them), a known phase, finite times. */
static const char *core_problem(const FmuCore *s)
{
    int vr;
    if (s->phase != PH_INSTANTIATED && s->phase != PH_INIT && s->phase != PH_STEP &&
        s->phase != PH_TERMINATED && s->phase != PH_ERROR)
        return "unknown phase";
    if (!isfinite(s->time) || !isfinite(s->start_time))
        return "time not finite";
    for (vr = 0; vr < FMU_NVARS; vr++) {
        double x = s->value[vr];
        if (FMU_VARS[vr].type == FMU_STRING) {
#if FMU_NCHOICE_LISTS
            if (!(x >= 0.0 && x < CHOICE_COUNT[FMU_VARS[vr].choices] && x == floor(x)))
#endif
                return "a String variable holds no valid choice";
        } else if (FMU_VARS[vr].type == FMU_BOOLEAN) {
            if (x != 0.0 && x != 1.0)
                return "a Boolean variable is neither true nor false";
        } else if (FMU_VARS[vr].causality == FMU_OUTPUT ? !isfinite(x) : fmu_rejection(vr, x) != NULL) {
            return "a variable is outside its allowed range";
        }
    }
    return NULL;
}

/* fmi2OK when the state at `h` (`size` bytes, from fmi2GetFMUstate or from outside) can be used,
 * else fmi2Error with the reason logged. */
static fmi2Status check_state(FmuInstance *fmu, const StateHeader *h, size_t size, const char *function)
{
    const char *why;
    if (size < FIXED_SIZE || h->magic != STATE_MAGIC || h->size != size)
        return fail(fmu, function, "not a state of this FMU");
    if (h->checksum != fnv1a(CORE_AT(h), size - sizeof *h))
        return fail(fmu, function, "state rejected: checksum mismatch (a corrupted copy)");
    why = core_problem(CORE_AT(h));
    if (!why)
        why = model_state_problem(fmu, CORE_AT(h), PAYLOAD_AT(h), size - FIXED_SIZE);
    return why ? fail(fmu, function, "state rejected: %s", why) : fmi2OK;
}

#define STATEFUL (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    StateHeader *saved;
    size_t payload, size;
    BEGIN(c, STATEFUL & ~PH_ERROR, "fmi2GetFMUstate")
    if (!FMUstate)
        return fail(fmu, "fmi2GetFMUstate", "FMUstate must not be NULL");
    fmu->msg[0] = '\0';
    payload = model_state_size(fmu);
    if (fmu->msg[0])
        return fail(fmu, "fmi2GetFMUstate", "%s", fmu->msg);
    size = FIXED_SIZE + payload;
    saved = (StateHeader *)*FMUstate;
    if (saved && saved->magic == STATE_MAGIC && saved->size != size) {
        /* a state to overwrite (FMI allows it) of another size: a Python model's payload varies */
        StateHeader *grown = (StateHeader *)realloc(saved, size);
        if (!grown)
            return fail(fmu, "fmi2GetFMUstate", "out of memory");
        saved = grown;
    } else if (!saved || saved->magic != STATE_MAGIC) {
        saved = (StateHeader *)malloc(size);
        if (!saved)
            return fail(fmu, "fmi2GetFMUstate", "out of memory");
    }
    saved->magic = STATE_MAGIC;
    saved->size = (uint32_t)size;
    *CORE_AT(saved) = fmu->s;
    model_state_write(fmu, PAYLOAD_AT(saved));
    saved->checksum = fnv1a(CORE_AT(saved), size - sizeof *saved);
    *FMUstate = saved;
    return fmi2OK;
}

static fmi2Status restore(FmuInstance *fmu, const StateHeader *saved, const char *function)
{
    FmuCore before;
    if (check_state(fmu, saved, saved->size, function) != fmi2OK)
        return fmi2Error;
    /* the values first: a backend rebuilds its model from the saved parameters */
    before = fmu->s;
    fmu->s = *CORE_AT(saved);
    if (model_state_restore(fmu, CORE_AT(saved), PAYLOAD_AT(saved), saved->size - FIXED_SIZE)) {
        fmu->s = before;
        return fail(fmu, function, "state rejected: %s", fmu->msg);
    }
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    const StateHeader *saved = (const StateHeader *)FMUstate;
    BEGIN(c, STATEFUL, "fmi2SetFMUstate")
    if (!saved || saved->magic != STATE_MAGIC)
        return fail(fmu, "fmi2SetFMUstate", "not a state of this FMU");
    return restore(fmu, saved, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN(c, STATEFUL, "fmi2FreeFMUstate")
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    const StateHeader *saved = (const StateHeader *)FMUstate;
    BEGIN(c, STATEFUL, "fmi2SerializedFMUstateSize")
    if (!size)
        return fail(fmu, "fmi2SerializedFMUstateSize", "size must not be NULL");
    if (!saved || saved->magic != STATE_MAGIC)
        return fail(fmu, "fmi2SerializedFMUstateSize", "not a state of this FMU");
    *size = saved->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    const StateHeader *saved = (const StateHeader *)FMUstate;
    BEGIN(c, STATEFUL, "fmi2SerializeFMUstate")
    if (!saved || saved->magic != STATE_MAGIC || !serializedState || size < saved->size)
        return fail(fmu, "fmi2SerializeFMUstate", "needs a state and %lu bytes, got %lu",
                    (unsigned long)(saved && saved->magic == STATE_MAGIC ? saved->size : 0), (unsigned long)size);
    memcpy(serializedState, saved, saved->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    StateHeader header, *copy;
    BEGIN(c, STATEFUL, "fmi2DeSerializeFMUstate")
    if (!serializedState || !FMUstate || size < FIXED_SIZE || size > 0xFFFFFFFFu)
        return fail(fmu, "fmi2DeSerializeFMUstate", "a state of this FMU has at least %u bytes, got %lu",
                    (unsigned)FIXED_SIZE, (unsigned long)size);
    memcpy(&header, serializedState, sizeof header);
    if (header.magic != STATE_MAGIC)
        return fail(fmu, "fmi2DeSerializeFMUstate", "not a state of this FMU");
    if (header.size != size)
        return fail(fmu, "fmi2DeSerializeFMUstate", "a state of this FMU has %lu bytes (its header says), "
                    "got %lu: a truncated or padded copy", (unsigned long)header.size, (unsigned long)size);
    /* an aligned copy: the bytes may sit anywhere in the host's buffer */
    copy = (StateHeader *)malloc(size);
    if (!copy)
        return fail(fmu, "fmi2DeSerializeFMUstate", "out of memory");
    memcpy(copy, serializedState, size);
    if (check_state(fmu, copy, size, "fmi2DeSerializeFMUstate") != fmi2OK) {
        free(copy);
        return fmi2Error;
    }
    free(*FMUstate);
    *FMUstate = copy;
    return fmi2OK;
}
