/* The DRC backend of the FMI core (core/model.h): the Delayed Reference Control law of
 * drc_law.c as an FMU model.
 *
 * Binding: the generated fmu_config.h lists, for every FMU variable, the field of the law's
 * parameter, input or output struct (DrcParams, DrcInputs, DrcOutputs of drc_law.h) of the same
 * name (FMU_BINDINGS: k_crank -> DrcParams.k[0], A_dir[1,2] -> DrcParams.A_dir[0][1], ...). The
 * offsetof tables below copy the values in and out, so a parameter, input or output declared in
 * drc_fmu/control/parameters.py with a field of the same name in drc_law.h needs nothing here.
 *
 * An FMU state's payload is the whole DrcLaw struct, so fmi2GetFMUstate / fmi2SetFMUstate and
 * their serialized form replay bit-exactly; model_state_problem validates every field of a
 * payload from outside that the law indexes with, loops over or divides by.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"
#include "drc_law.h"

typedef struct {
    DrcLaw law;
} DrcModel;

/* ------------------------------------------------------------ the binding */
typedef struct {
    int vr;
    size_t offset;          /* into DrcParams, DrcInputs or DrcOutputs, by the variable's causality */
} Binding;

#define DRC_BIND(vr, STRUCT, field) { vr, offsetof(STRUCT, field) },
static const Binding BINDINGS[] = { FMU_BINDINGS(DRC_BIND) };
#undef DRC_BIND
#define N_BINDINGS ((int)(sizeof BINDINGS / sizeof BINDINGS[0]))

/* Copy the values of one causality into its struct (Real -> double, Boolean and String -> int). */
static void bind_in(const double *value, int causality, void *to)
{
    int i;
    for (i = 0; i < N_BINDINGS; i++) {
        const FmuVariable *var = &FMU_VARS[BINDINGS[i].vr];
        char *field = (char *)to + BINDINGS[i].offset;
        if (var->causality != causality)
            continue;
        if (var->type == FMU_REAL)
            *(double *)field = value[BINDINGS[i].vr];
        else
            *(int *)field = (int)value[BINDINGS[i].vr];
    }
}

static void bind_out(const DrcOutputs *out, double *value)
{
    int i;
    for (i = 0; i < N_BINDINGS; i++)
        if (FMU_VARS[BINDINGS[i].vr].causality == FMU_OUTPUT)
            value[BINDINGS[i].vr] = *(const double *)((const char *)out + BINDINGS[i].offset);
}

/* The law's parameters from the variable values. */
static void read_params(const double *value, DrcParams *p)
{
    memset(p, 0, sizeof *p);
    bind_in(value, FMU_PARAMETER, p);
#if DRC_PLAN_INPUT
    {
        /* no built-in plan (its parameters are not FMU variables): constants that keep the
         * unused motion law well defined */
        int i;
        for (i = 0; i < DRC_R; i++)
            p->q_end[i] = p->q_start[i];
        p->t_start = 0.0;
        p->t_motion = 1.0;
        p->profile = 0;
        p->accel_fraction = 0.5;
    }
#endif
}

/* ------------------------------------------------------------ the backend */
int model_new(FmuInstance *fmu, const char *resources)
{
    (void)resources;
    fmu->model = calloc(1, sizeof(DrcModel));
    if (!fmu->model) {
        snprintf(fmu->msg, sizeof fmu->msg, "out of memory");
        return 1;
    }
    return 0;
}

void model_free(FmuInstance *fmu)
{
    free(fmu->model);
    fmu->model = NULL;
}

int model_reset(FmuInstance *fmu)
{
    memset(fmu->model, 0, sizeof(DrcModel));
    return 0;
}

int model_initialize(FmuInstance *fmu)
{
    DrcModel *m = (DrcModel *)fmu->model;
    DrcParams p;
    DrcOutputs out;
    read_params(fmu->s.value, &p);
    if (drc_check(&p, fmu->msg, sizeof fmu->msg))
        return 1;
    if (fabs(fmu->s.start_time) / p.sample_period >= 4503599627370496.0) {   /* 2^52 */
        char a[32];
        snprintf(fmu->msg, sizeof fmu->msg, "startTime = %s s rejected: too large to count samples of "
                 "sample_period on it (|startTime| / sample_period must be < 2^52)",
                 fmu_num(a, fmu->s.start_time));
        return 1;
    }
    drc_init(&m->law, &p, fmu->s.start_time);
    if (drc_outputs(&m->law, &out, fmu->msg, sizeof fmu->msg))
        return 1;
    bind_out(&out, fmu->s.value);
    return 0;
}

/* In initialization mode the outputs follow the parameters set so far. */
void model_preview(FmuInstance *fmu)
{
    DrcModel *m = (DrcModel *)fmu->model;
    DrcParams p;
    DrcOutputs out;
    read_params(fmu->s.value, &p);
    drc_init(&m->law, &p, fmu->s.start_time);
    if (drc_outputs(&m->law, &out, fmu->msg, sizeof fmu->msg) == 0)
        bind_out(&out, fmu->s.value);
}

int model_step(FmuInstance *fmu, double t, double h)
{
    DrcLaw *law = &((DrcModel *)fmu->model)->law;
    DrcInputs in;
    DrcOutputs out;
    char a[32], b[32], text[640];
    if ((t + h - law->t0) / law->p.sample_period - (double)law->n > DRC_MAX_SAMPLES_PER_STEP) {
        snprintf(fmu->msg, sizeof fmu->msg, "communicationStepSize = %s s rejected: it spans more than %.0e "
                 "samples of sample_period = %s s; take shorter steps", fmu_num(a, h),
                 DRC_MAX_SAMPLES_PER_STEP, fmu_num(b, law->p.sample_period));
        return 1;
    }
    memset(&in, 0, sizeof in);
    bind_in(fmu->s.value, FMU_INPUT, &in);
    /* a step that fails changes nothing (drc_step restores the law's state) */
    if (drc_step(law, t, h, &in, &out, text, sizeof text)) {
        snprintf(fmu->msg, sizeof fmu->msg, "at t = %s s: %s", fmu_num(a, t), text);
        return 1;
    }
    bind_out(&out, fmu->s.value);
    return 0;
}

/* -------------------------------------------------------------- FMU state */
size_t model_state_size(FmuInstance *fmu)
{
    (void)fmu;
    return sizeof(DrcLaw);
}

void model_state_write(FmuInstance *fmu, void *to)
{
    memcpy(to, &((DrcModel *)fmu->model)->law, sizeof(DrcLaw));
}

static int finite_all(const double *x, int count)
{
    int i;
    for (i = 0; i < count; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* The law's parameters and derived constants are rebuilt from the (already checked) values and
 * must match; its counters must lie inside their arrays. */
const char *model_state_problem(const FmuInstance *fmu, const FmuCore *s, const void *payload, size_t size)
{
    /* the core hands payloads over in its own (malloc-aligned) buffers */
    const DrcLaw *law = (const DrcLaw *)payload;
    DrcParams p;
    DrcLaw *rebuilt;
    const char *why = NULL;
    (void)fmu;
    if (size != sizeof(DrcLaw))
        return "not a state of this FMU";
    if (!(s->phase & (PH_STEP | PH_TERMINATED | PH_ERROR)))
        return NULL;   /* the law is rebuilt from the values at fmi2ExitInitializationMode */
    read_params(s->value, &p);
    if (!isfinite(law->t0) || fabs(law->t0) / p.sample_period >= 4503599627370496.0)
        return "law start time not usable";
    rebuilt = (DrcLaw *)malloc(sizeof *rebuilt);   /* a planner's history is too large for a thread's stack */
    if (!rebuilt)
        return "out of memory";
    drc_init(rebuilt, &p, law->t0);
    if (memcmp(rebuilt->A, law->A, sizeof rebuilt->A) != 0 || rebuilt->decay != law->decay ||
        rebuilt->t_end != law->t_end || memcmp(rebuilt->joint, law->joint, sizeof rebuilt->joint) != 0 ||
        memcmp(rebuilt->p.k, law->p.k, sizeof p.k) != 0 || rebuilt->p.sample_period != law->p.sample_period ||
        rebuilt->p.I_cut != law->p.I_cut || rebuilt->p.psi != law->p.psi ||
        rebuilt->p.drc_enabled != law->p.drc_enabled || rebuilt->p.profile != law->p.profile ||
        memcmp(rebuilt->p.C, law->p.C, sizeof p.C) != 0 ||
        /* the plan's shaper, the strain the delay reads, the correction and its coefficients */
        rebuilt->p.drc_strain != law->p.drc_strain || rebuilt->p.map_angle != law->p.map_angle ||
        rebuilt->p.dq_enabled != law->p.dq_enabled || rebuilt->needs_y != law->needs_y ||
        memcmp(rebuilt->p.dq_gain, law->p.dq_gain, sizeof p.dq_gain) != 0 ||
        rebuilt->p.dq_max != law->p.dq_max || rebuilt->coef.hp_c != law->coef.hp_c ||
        rebuilt->coef.hp_d != law->coef.hp_d || rebuilt->coef.b0 != law->coef.b0 ||
        rebuilt->coef.a1 != law->coef.a1 || rebuilt->coef.a2 != law->coef.a2 ||
        rebuilt->coef.step_max != law->coef.step_max || rebuilt->coef.fade_step != law->coef.fade_step ||
        rebuilt->coef.fade_now != law->coef.fade_now || rebuilt->pulses != law->pulses ||
        memcmp(rebuilt->pulse_a, law->pulse_a, sizeof law->pulse_a) != 0 ||
        memcmp(rebuilt->pulse_t, law->pulse_t, sizeof law->pulse_t) != 0)
        why = "the law does not match the saved parameters";
    free(rebuilt);
    if (why)
        return why;
    if (law->n < 0 || (double)law->n > (s->time - law->t0) / p.sample_period + 2.0)
        return "sample counter outside the run";
    if (!isfinite(law->tau) || (law->latched_valid != 0 && law->latched_valid != 1) ||
        !finite_all((const double *)&law->latched, (int)(sizeof law->latched / sizeof(double))) ||
        !finite_all(law->held, DRC_R) || !finite_all(law->held_y, DRC_N))
        return "law state not finite";
    if ((law->corr.fresh != 0 && law->corr.fresh != 1) || !(law->corr.authority >= 0.0 && law->corr.authority <= 1.0) ||
        !finite_all(&law->corr.hp1[0][0], 2 * DRC_R) || !finite_all(&law->corr.hp2[0][0], 2 * DRC_R) ||
        !finite_all(&law->corr.lp[0][0], 4 * DRC_R) || !finite_all(law->corr.dq, DRC_R) ||
        !finite_all(law->corr.dq_prev, DRC_R))
        return "correction state corrupted";
#if DRC_PLAN_INPUT
    if (law->h_first < 0 || law->h_first > DRC_HISTORY || law->h_count < 1 ||
        law->h_count > DRC_HISTORY || (law->h_dropped != 0 && law->h_dropped != 1) ||
        !finite_all(law->ht, DRC_HISTORY + 1) || !finite_all(&law->hq[0][0], (DRC_HISTORY + 1) * DRC_R) ||
        !finite_all(&law->hqd[0][0], (DRC_HISTORY + 1) * DRC_R))
        return "plan history corrupted";
#endif
    return NULL;
}

int model_state_restore(FmuInstance *fmu, const FmuCore *core, const void *payload, size_t size)
{
    (void)core;
    (void)size;
    memcpy(&((DrcModel *)fmu->model)->law, payload, sizeof(DrcLaw));
    return 0;
}
