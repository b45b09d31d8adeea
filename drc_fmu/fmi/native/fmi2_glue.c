/* FMI 2.0 co-simulation interface of the DRC law (drc_law.c): the FMI rules, no maths.
 *
 * The variable table (value references, names, types, causalities, start values,
 * ranges) is the X-macro DRC_VARIABLES of the generated drc_config.h, written by
 * drc_fmu/fmi/native_build.py from the parameter declaration
 * (drc_fmu/control/parameters.py): the one home of every name and range. Every
 * value is stored in one array indexed by value reference (Booleans as 0/1, the
 * String `profile` as the index of its choice).
 *
 * Rules (docs/drc.md, "FMI behaviour"): a bad value in fmi2Set* (NaN, inf, out of
 * range, unknown choice, wrong type or causality), a call out of order, a zero or
 * negative step and a communication point that is not the FMU's time return
 * fmi2Error and log the reason (variable, value, allowed range); the instance then
 * accepts only getters, fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance, as FMI 2.0
 * prescribes after fmi2Error. The FMU state is the whole DrcState struct, so
 * fmi2GetFMUstate / fmi2SetFMUstate and their serialized form replay bit-exactly.
 * No global mutable data: any number of instances per process.
 *
 * Length: the whole FMI 2.0 co-simulation API (33 functions, each a few lines of checks) in one
 * file, as the issue and the Reference FMUs have it; the maths is in drc_law.c / drc_plan.c.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drc_config.h"
#include "drc_law.h"

/* A tool compiling the source FMU may define FMI2_FUNCTION_PREFIX; the header then renames
 * every fmi2 function below. The linux64 binary exports the plain names. */
#include "fmi2Functions.h"

/* ------------------------------------------------------------ variable table */
enum { DRC_REAL, DRC_BOOLEAN, DRC_STRING };
enum { DRC_INPUT, DRC_OUTPUT, DRC_PARAMETER };
enum { DRC_HAS_LOW = 1, DRC_HAS_HIGH = 2, DRC_LOW_OPEN = 4, DRC_HIGH_OPEN = 8 };

typedef struct {
    const char *name;
    int type, causality;
    double start, low, high;
    int flags;
    const char *range;      /* the allowed values in words, as the Python messages say them */
} DrcVariable;

#define DRC_ROW(vr, name, type, causality, start, low, high, flags, range) \
    { name, type, causality, start, low, high, flags, range },
static const DrcVariable VARS[DRC_NVARS] = { DRC_VARIABLES(DRC_ROW) };
#undef DRC_ROW

static const char *const PROFILE_NAMES[DRC_PROFILE_COUNT] = DRC_PROFILE_NAMES;

/* -------------------------------------------------------------------- state */
enum { PH_INSTANTIATED = 1, PH_INIT = 2, PH_STEP = 4, PH_TERMINATED = 8, PH_ERROR = 16 };
#define PH_ANY (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

typedef struct {                 /* everything an FMU state saves */
    int phase;
    double time;                 /* s: the next communication point expected */
    double start_time;
    double value[DRC_NVARS];
    DrcLaw law;
} DrcState;

#define STATE_MAGIC 0x44524332u  /* "DRC2": DRC1 plus the checksum */

/* A saved state and its serialized form (the same bytes). A serialized state comes from outside
 * the FMU (a file, another process), so before any state is used the checksum (FNV-1a, 64 bit,
 * over the bytes of `s`) detects a corrupted copy, and state_problem() checks every field the
 * FMU indexes with, loops over or divides by: a crafted state is refused, never run. */
typedef struct {
    unsigned magic;
    unsigned size;
    uint64_t checksum;
    DrcState s;
} SavedState;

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

typedef struct {
    DrcState s;
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    char msg[640];
} Instance;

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

/* Log a message formatted here (numbers in shortest round-trip form). */
static void log_status(Instance *in, fmi2Status status, const char *category, const char *fmt, ...)
{
    char text[800];
    va_list ap;
    if (!in->cb.logger || (status == fmi2OK && !in->logging_on))
        return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the logger's message is a printf format: the text (which may quote a user's string) is its
     * argument, never the format itself */
    in->cb.logger(in->cb.componentEnvironment, in->name, status, category, "%s", text);
}

/* fmi2Error: the instance accepts only getters, SetFMUstate, Reset and Free afterwards. */
static fmi2Status fail(Instance *in, const char *function, const char *fmt, ...)
{
    char text[700];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    in->s.phase = PH_ERROR;
    log_status(in, fmi2Error, "logStatusError", "%s: %s", function, text);
    return fmi2Error;
}

/* The shortest of %.15g / %.17g that reads back as x: "0.012", not "0.012000000000000001". */
static const char *num(char buf[32], double x)
{
    snprintf(buf, 32, "%.15g", x);
    if (strtod(buf, NULL) != x)
        snprintf(buf, 32, "%.17g", x);
    return buf;
}

static int allowed(Instance *in, int phases, const char *function)
{
    if (in->s.phase & phases)
        return 1;
    fail(in, function, "not allowed in phase %s", phase_name(in->s.phase));
    return 0;
}

#define BEGIN(c, phases, function) \
    Instance *in = (Instance *)(c); \
    if (!in) return fmi2Error; \
    if (!allowed(in, phases, function)) return fmi2Error;

static void set_defaults(DrcState *s)
{
    int vr;
    memset(s, 0, sizeof *s);
    for (vr = 0; vr < DRC_NVARS; vr++)
        s->value[vr] = VARS[vr].start;
    s->phase = PH_INSTANTIATED;
}

/* The law's parameters from the variable values (VR_* offsets of drc_config.h). */
static void read_params(const double *v, DrcParams *p)
{
    int i, j;
    memset(p, 0, sizeof *p);
    for (j = 0; j < DRC_N; j++)
        p->k[j] = v[VR_K + j];
    for (i = 0; i < DRC_R; i++) {
        for (j = 0; j < DRC_N; j++)
            p->A_dir[i][j] = v[VR_A_DIR + i * DRC_N + j];
        for (j = 0; j < DRC_R; j++)
            p->C[i][j] = v[VR_C + i * DRC_R + j];
        p->q_start[i] = v[VR_Q_START + i];
    }
    p->I_cut = v[VR_I_CUT];
    p->psi = v[VR_PSI];
    p->drc_enabled = v[VR_DRC_ENABLED] != 0.0;
    p->sample_period = v[VR_SAMPLE_PERIOD];
#if DRC_PLAN_INPUT
    /* no built-in plan: constants that keep the unused motion law well defined */
    for (i = 0; i < DRC_R; i++)
        p->q_end[i] = p->q_start[i];
    p->t_start = 0.0;
    p->t_motion = 1.0;
    p->profile = 0;
    p->accel_fraction = 0.5;
#else
    for (i = 0; i < DRC_R; i++)
        p->q_end[i] = v[VR_Q_END + i];
    p->t_start = v[VR_T_START];
    p->t_motion = v[VR_T_MOTION];
    p->profile = (int)v[VR_PROFILE];
    p->accel_fraction = v[VR_ACCEL_FRACTION];
#endif
}

static void write_outputs(const DrcOutputs *out, double *v)
{
    int i;
    for (i = 0; i < DRC_R; i++) {
        v[VR_Q_REF + i] = out->q_ref[i];
        v[VR_QD_REF + i] = out->qd_ref[i];
        v[VR_BETA + i] = out->beta[i];
    }
    v[VR_TAU] = out->tau;
    v[VR_L] = out->l;
}

/* Why a value is not allowed for variable vr, or NULL (the scalar rules of the declaration). */
static const char *rejection(int vr, double x)
{
    const DrcVariable *var = &VARS[vr];
    if (var->type == DRC_REAL && !isfinite(x))
        return var->flags & (DRC_HAS_LOW | DRC_HAS_HIGH) ? "must be a finite number in" : "must be a finite number";
    if ((var->flags & DRC_HAS_LOW) && (x < var->low || ((var->flags & DRC_LOW_OPEN) && x == var->low)))
        return "must be in";
    if ((var->flags & DRC_HAS_HIGH) && (x > var->high || ((var->flags & DRC_HIGH_OPEN) && x == var->high)))
        return "must be in";
    return NULL;
}

/* Common checks of a setter: vr, type, causality, phase. */
static int settable(Instance *in, const char *function, fmi2ValueReference vr, int type)
{
    static const char *type_names[] = { "Real", "Boolean", "String" };
    if (vr >= DRC_NVARS) {
        fail(in, function, "no variable has value reference %u (this FMU has 0..%d)", (unsigned)vr, DRC_NVARS - 1);
        return 0;
    }
    if (VARS[vr].type != type) {
        fail(in, function, "%s is a %s, not a %s", VARS[vr].name, type_names[VARS[vr].type], type_names[type]);
        return 0;
    }
    if (VARS[vr].causality == DRC_OUTPUT) {
        fail(in, function, "%s is an output: it cannot be set", VARS[vr].name);
        return 0;
    }
    if (VARS[vr].causality == DRC_PARAMETER && !(in->s.phase & (PH_INSTANTIATED | PH_INIT))) {
        fail(in, function, "%s is a fixed parameter: set it before fmi2ExitInitializationMode "
             "(or after fmi2Reset)", VARS[vr].name);
        return 0;
    }
    return 1;
}

static int gettable(Instance *in, const char *function, fmi2ValueReference vr, int type)
{
    if (vr >= DRC_NVARS || VARS[vr].type != type) {
        fail(in, function, "value reference %u is not a variable of this type", (unsigned)vr);
        return 0;
    }
    return 1;
}

/* In initialization mode the outputs follow the parameters set so far. */
static void preview_outputs(Instance *in)
{
    DrcParams p;
    DrcOutputs out;
    read_params(in->s.value, &p);
    drc_init(&in->s.law, &p, in->s.start_time);
    if (drc_outputs(&in->s.law, &out, in->msg, sizeof in->msg) == 0)
        write_outputs(&out, in->s.value);
}

/* ------------------------------------------------------- FMI 2.0 functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *in;
    const char *name = instanceName ? instanceName : "DRC";
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions)
        return NULL;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              fmuType != fmi2CoSimulation
                                  ? "fmi2Instantiate: this FMU supports co-simulation only"
                                  : "fmi2Instantiate: GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    in = (Instance *)calloc(1, sizeof *in);
    if (!in)
        return NULL;
    in->name = (char *)malloc(strlen(name) + 1);
    if (!in->name) {
        free(in);
        return NULL;
    }
    strcpy(in->name, name);
    in->cb = *functions;
    in->logging_on = loggingOn != 0;
    set_defaults(&in->s);
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = (Instance *)c;
    if (!in)
        return;
    free(in->name);
    free(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN(c, PH_ANY, "fmi2SetDebugLogging")
    (void)nCategories;
    (void)categories;
    in->logging_on = loggingOn != 0;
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
    if (!isfinite(startTime))
    {
        char a[32];
        return fail(in, "fmi2SetupExperiment", "startTime = %s s must be finite", num(a, startTime));
    }
    in->s.start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN(c, PH_INSTANTIATED, "fmi2EnterInitializationMode")
    in->s.phase = PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    DrcParams p;
    DrcOutputs out;
    BEGIN(c, PH_INIT, "fmi2ExitInitializationMode")
    read_params(in->s.value, &p);
    if (drc_check(&p, in->msg, sizeof in->msg))
        return fail(in, "fmi2ExitInitializationMode", "%s", in->msg);
    if (fabs(in->s.start_time) / p.sample_period >= 4503599627370496.0) {   /* 2^52 */
        char a[32];
        return fail(in, "fmi2ExitInitializationMode", "startTime = %s s rejected: too large to count "
                    "samples of sample_period on it (|startTime| / sample_period must be < 2^52)",
                    num(a, in->s.start_time));
    }
    drc_init(&in->s.law, &p, in->s.start_time);
    if (drc_outputs(&in->s.law, &out, in->msg, sizeof in->msg))
        return fail(in, "fmi2ExitInitializationMode", "%s", in->msg);
    write_outputs(&out, in->s.value);
    in->s.time = in->s.start_time;
    in->s.phase = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN(c, PH_STEP, "fmi2Terminate")
    in->s.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN(c, PH_ANY, "fmi2Reset")
    set_defaults(&in->s);
    return fmi2OK;
}

/* ---------------------------------------------------------------- getters */
#define GETTABLE (PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    size_t i;
    BEGIN(c, GETTABLE, "fmi2GetReal")
    if (nvr && (!vr || !value))
        return fail(in, "fmi2GetReal", "vr and value must not be NULL");
    if (in->s.phase == PH_INIT)
        preview_outputs(in);
    for (i = 0; i < nvr; i++) {
        if (!gettable(in, "fmi2GetReal", vr[i], DRC_REAL))
            return fmi2Error;
        value[i] = in->s.value[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    BEGIN(c, GETTABLE, "fmi2GetInteger")
    (void)vr;
    (void)value;
    return nvr ? fail(in, "fmi2GetInteger", "this FMU has no Integer variables") : fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    size_t i;
    BEGIN(c, GETTABLE, "fmi2GetBoolean")
    if (nvr && (!vr || !value))
        return fail(in, "fmi2GetBoolean", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!gettable(in, "fmi2GetBoolean", vr[i], DRC_BOOLEAN))
            return fmi2Error;
        value[i] = in->s.value[vr[i]] != 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    size_t i;
    BEGIN(c, GETTABLE, "fmi2GetString")
    if (nvr && (!vr || !value))
        return fail(in, "fmi2GetString", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!gettable(in, "fmi2GetString", vr[i], DRC_STRING))
            return fmi2Error;
        value[i] = PROFILE_NAMES[(int)in->s.value[vr[i]]];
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
        return fail(in, "fmi2SetReal", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        const char *why;
        char text[32];
        if (!settable(in, "fmi2SetReal", vr[i], DRC_REAL))
            return fmi2Error;
        why = rejection((int)vr[i], value[i]);
        if (why)
            return fail(in, "fmi2SetReal", "%s = %s rejected: %s %s", VARS[vr[i]].name, num(text, value[i]),
                        why, VARS[vr[i]].range);
        in->s.value[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    BEGIN(c, SETTABLE, "fmi2SetInteger")
    (void)value;
    if (nvr)
        return fail(in, "fmi2SetInteger", "this FMU has no Integer variables (value reference %u)",
                    vr ? (unsigned)vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    size_t i;
    BEGIN(c, SETTABLE, "fmi2SetBoolean")
    if (nvr && (!vr || !value))
        return fail(in, "fmi2SetBoolean", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!settable(in, "fmi2SetBoolean", vr[i], DRC_BOOLEAN))
            return fmi2Error;
        in->s.value[vr[i]] = value[i] ? 1.0 : 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    size_t i;
    int k;
    BEGIN(c, SETTABLE, "fmi2SetString")
    if (nvr && (!vr || !value))
        return fail(in, "fmi2SetString", "vr and value must not be NULL");
    for (i = 0; i < nvr; i++) {
        if (!settable(in, "fmi2SetString", vr[i], DRC_STRING))
            return fmi2Error;
        for (k = 0; k < DRC_PROFILE_COUNT; k++)
            if (value[i] && strcmp(value[i], PROFILE_NAMES[k]) == 0)
                break;
        if (k == DRC_PROFILE_COUNT)
            return fail(in, "fmi2SetString", "%s = '%.100s' rejected: must be %s", VARS[vr[i]].name,
                        value[i] ? value[i] : "(null)", VARS[vr[i]].range);
        in->s.value[vr[i]] = (double)k;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ step */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    double t = currentCommunicationPoint, h = communicationStepSize, *v;
    const double *plan = NULL, *plan_rate = NULL;
    DrcOutputs out;
    char a[32], b[32];
    BEGIN(c, PH_STEP, "fmi2DoStep")
    (void)noSetFMUStatePriorToCurrentPoint;
    v = in->s.value;
    if (!(h > 0.0) || !isfinite(h))
        return fail(in, "fmi2DoStep", "communicationStepSize = %s s rejected: must be a finite number "
                    "in (0, inf)", num(a, h));
    if ((t + h - in->s.law.t0) / in->s.law.p.sample_period - (double)in->s.law.n > DRC_MAX_SAMPLES_PER_STEP)
        return fail(in, "fmi2DoStep", "communicationStepSize = %s s rejected: it spans more than %.0e samples "
                    "of sample_period = %s s; take shorter steps", num(a, h), DRC_MAX_SAMPLES_PER_STEP,
                    num(b, in->s.law.p.sample_period));
    /* contiguous steps: the master's t_k = t0 + k h and the FMU's sum of steps differ by round-off */
    if (!isfinite(t) || fabs(t - in->s.time) > 1e-9 * (1.0 + fabs(in->s.time)))
        return fail(in, "fmi2DoStep", "currentCommunicationPoint = %s s rejected: the FMU is at "
                    "t = %s s (%s); restore an earlier state with fmi2SetFMUstate to go back",
                    num(a, t), num(b, in->s.time),
                    t < in->s.time ? "time must not go backwards" : "steps must be contiguous");
#if DRC_PLAN_INPUT
    plan = &v[VR_Q_PLAN];
    plan_rate = &v[VR_QD_PLAN];
#endif
    /* a step that fails changes nothing (drc_step restores the law's state) */
    if (drc_step(&in->s.law, t, h, &v[VR_STRAIN], plan, plan_rate, &out, in->msg, sizeof in->msg))
        return fail(in, "fmi2DoStep", "at t = %s s: %s", num(a, t), in->msg);
    write_outputs(&out, v);
    in->s.time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    BEGIN(c, PH_ANY, "fmi2CancelStep")
    return fail(in, "fmi2CancelStep", "fmi2DoStep always completes synchronously: nothing to cancel");
}

static fmi2Status no_status(fmi2Component c, const char *function)
{
    BEGIN(c, PH_ANY, function)
    log_status(in, fmi2Discard, "logStatusError", "%s: fmi2DoStep never returns fmi2Pending: no "
               "asynchronous status to report", function);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    (void)s;
    (void)value;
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
    (void)s;
    (void)value;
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
    return fail(in, "fmi2SetRealInputDerivatives", "not supported (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    BEGIN(c, PH_ANY, "fmi2GetRealOutputDerivatives")
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(in, "fmi2GetRealOutputDerivatives", "not supported (maxOutputDerivativeOrder = 0)");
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
    return fail(in, "fmi2GetDirectionalDerivative", "not supported (providesDirectionalDerivative = false)");
}

/* -------------------------------------------------------------- FMU state */
static int finite_all(const double *x, int count)
{
    int i;
    for (i = 0; i < count; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* Why a restored state cannot be used, or NULL. Values are checked by the declaration's rules
 * (as fmi2Set* checks them); the law's parameters and derived constants are rebuilt from those
 * values and must match; its counters must lie inside their arrays. */
static const char *state_problem(const DrcState *s)
{
    int vr;
    DrcParams p;
    DrcLaw rebuilt;
    if (s->phase != PH_INSTANTIATED && s->phase != PH_INIT && s->phase != PH_STEP &&
        s->phase != PH_TERMINATED && s->phase != PH_ERROR)
        return "unknown phase";
    if (!isfinite(s->time) || !isfinite(s->start_time))
        return "time not finite";
    for (vr = 0; vr < DRC_NVARS; vr++) {
        double x = s->value[vr];
        if (VARS[vr].type == DRC_STRING) {
            if (!(x >= 0.0 && x < DRC_PROFILE_COUNT && x == floor(x)))
                return "a String variable holds no valid choice";
        } else if (VARS[vr].type == DRC_BOOLEAN) {
            if (x != 0.0 && x != 1.0)
                return "a Boolean variable is neither true nor false";
        } else if (VARS[vr].causality == DRC_OUTPUT ? !isfinite(x) : rejection(vr, x) != NULL) {
            return "a variable is outside its allowed range";
        }
    }
    if (!(s->phase & (PH_STEP | PH_TERMINATED | PH_ERROR)))
        return NULL;   /* the law is rebuilt from the values at fmi2ExitInitializationMode */
    read_params(s->value, &p);
    if (!isfinite(s->law.t0) || fabs(s->law.t0) / p.sample_period >= 4503599627370496.0)
        return "law start time not usable";
    drc_init(&rebuilt, &p, s->law.t0);
    if (memcmp(rebuilt.A, s->law.A, sizeof rebuilt.A) != 0 || rebuilt.decay != s->law.decay ||
        rebuilt.t_end != s->law.t_end || memcmp(rebuilt.joint, s->law.joint, sizeof rebuilt.joint) != 0 ||
        memcmp(rebuilt.p.k, s->law.p.k, sizeof p.k) != 0 || rebuilt.p.sample_period != s->law.p.sample_period ||
        rebuilt.p.I_cut != s->law.p.I_cut || rebuilt.p.psi != s->law.p.psi ||
        rebuilt.p.drc_enabled != s->law.p.drc_enabled || rebuilt.p.profile != s->law.p.profile ||
        memcmp(rebuilt.p.C, s->law.p.C, sizeof p.C) != 0)
        return "the law does not match the saved parameters";
    if (s->law.n < 0 || (double)s->law.n > (s->time - s->law.t0) / p.sample_period + 2.0)
        return "sample counter outside the run";
    if (!isfinite(s->law.tau) || (s->law.latched_valid != 0 && s->law.latched_valid != 1) ||
        !finite_all(s->law.latched, DRC_R) || !finite_all(s->law.held, DRC_R))
        return "law state not finite";
#if DRC_PLAN_INPUT
    if (s->law.h_first < 0 || s->law.h_first > DRC_HISTORY || s->law.h_count < 1 ||
        s->law.h_count > DRC_HISTORY || (s->law.h_dropped != 0 && s->law.h_dropped != 1) ||
        !finite_all(s->law.ht, DRC_HISTORY + 1) || !finite_all(&s->law.hq[0][0], (DRC_HISTORY + 1) * DRC_R) ||
        !finite_all(&s->law.hqd[0][0], (DRC_HISTORY + 1) * DRC_R))
        return "plan history corrupted";
#endif
    return NULL;
}
#define STATEFUL (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_TERMINATED | PH_ERROR)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    SavedState *saved;
    BEGIN(c, STATEFUL & ~PH_ERROR, "fmi2GetFMUstate")
    if (!FMUstate)
        return fail(in, "fmi2GetFMUstate", "FMUstate must not be NULL");
    saved = (SavedState *)*FMUstate;
    if (!saved) {
        saved = (SavedState *)malloc(sizeof *saved);
        if (!saved)
            return fail(in, "fmi2GetFMUstate", "out of memory");
    }
    saved->magic = STATE_MAGIC;
    saved->size = (unsigned)sizeof *saved;
    saved->s = in->s;
    saved->checksum = fnv1a(&saved->s, sizeof saved->s);
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    const SavedState *saved = (const SavedState *)FMUstate;
    const char *why;
    BEGIN(c, STATEFUL, "fmi2SetFMUstate")
    if (!saved || saved->magic != STATE_MAGIC || saved->size != sizeof *saved)
        return fail(in, "fmi2SetFMUstate", "not a state of this FMU");
    if (saved->checksum != fnv1a(&saved->s, sizeof saved->s))
        return fail(in, "fmi2SetFMUstate", "state rejected: checksum mismatch (a corrupted copy)");
    why = state_problem(&saved->s);
    if (why)
        return fail(in, "fmi2SetFMUstate", "state rejected: %s", why);
    in->s = saved->s;
    return fmi2OK;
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
    BEGIN(c, STATEFUL, "fmi2SerializedFMUstateSize")
    (void)FMUstate;
    if (!size)
        return fail(in, "fmi2SerializedFMUstateSize", "size must not be NULL");
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN(c, STATEFUL, "fmi2SerializeFMUstate")
    if (!FMUstate || !serializedState || size < sizeof(SavedState))
        return fail(in, "fmi2SerializeFMUstate", "needs a state and %u bytes, got %lu",
                    (unsigned)sizeof(SavedState), (unsigned long)size);
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    unsigned header[2];
    BEGIN(c, STATEFUL, "fmi2DeSerializeFMUstate")
    if (!serializedState || !FMUstate || size != sizeof(SavedState))
        return fail(in, "fmi2DeSerializeFMUstate", "a state of this FMU has %u bytes, got %lu",
                    (unsigned)sizeof(SavedState), (unsigned long)size);
    memcpy(header, serializedState, sizeof header);
    if (header[0] != STATE_MAGIC || header[1] != sizeof(SavedState))
        return fail(in, "fmi2DeSerializeFMUstate", "not a state of this FMU");
    {
        SavedState probe;
        const char *why;
        memcpy(&probe, serializedState, sizeof probe);
        if (probe.checksum != fnv1a(&probe.s, sizeof probe.s))
            return fail(in, "fmi2DeSerializeFMUstate", "state rejected: checksum mismatch (a corrupted copy)");
        why = state_problem(&probe.s);
        if (why)
            return fail(in, "fmi2DeSerializeFMUstate", "state rejected: %s", why);
    }
    if (!*FMUstate) {
        *FMUstate = malloc(sizeof(SavedState));
        if (!*FMUstate)
            return fail(in, "fmi2DeSerializeFMUstate", "out of memory");
    }
    memcpy(*FMUstate, serializedState, sizeof(SavedState));
    return fmi2OK;
}
