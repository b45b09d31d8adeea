/* The C law for Python (drc_fmu/control/native_law.py): the controller of drc_law.c behind a
 * flat array of values indexed by FMU value reference, bound to the law's structs by the same
 * generated table as the FMU (fmu_config.h, FMU_BINDINGS) and range-checked by the same table
 * (FMU_VARIABLES). Not part of the FMU: the FMU's own core does this there, with FMI around it.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "drc_law.h"

/* The generated table's tokens (the values of drc_fmu/fmi/core/model.h). */
enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN, FMU_STRING };
enum { FMU_INPUT, FMU_OUTPUT, FMU_PARAMETER };
enum { FMU_HAS_LOW = 1, FMU_HAS_HIGH = 2, FMU_LOW_OPEN = 4, FMU_HIGH_OPEN = 8 };

#include "fmu_config.h"

#define WHICH_DrcParams 0
#define WHICH_DrcInputs 1
#define WHICH_DrcOutputs 2

typedef struct {
    int vr, which;
    size_t offset, size;
} Binding;

#define DRC_BIND(vr, STRUCT, field) { vr, WHICH_##STRUCT, offsetof(STRUCT, field), sizeof(((STRUCT *)0)->field) },
static const Binding BINDINGS[] = { FMU_BINDINGS(DRC_BIND) };
#undef DRC_BIND
#define N_BINDINGS ((int)(sizeof BINDINGS / sizeof BINDINGS[0]))

typedef struct {
    const char *name;
    int causality;
    double low, high;
    int flags;
    const char *range;
} Limits;

#define DRC_LIMITS(vr, name, type, causality, start, low, high, flags, range, choices) \
    { name, causality, low, high, flags, range },
static const Limits LIMITS[] = { FMU_VARIABLES(DRC_LIMITS) };
#undef DRC_LIMITS

static void copy_in(const double *values, int which, void *to)
{
    int i;
    for (i = 0; i < N_BINDINGS; i++) {
        char *field = (char *)to + BINDINGS[i].offset;
        if (BINDINGS[i].which != which)
            continue;
        if (BINDINGS[i].size == sizeof(double))
            *(double *)field = values[BINDINGS[i].vr];
        else
            *(int *)field = (int)values[BINDINGS[i].vr];
    }
}

static void copy_out(const DrcOutputs *out, double *values)
{
    int i;
    for (i = 0; i < N_BINDINGS; i++)
        if (BINDINGS[i].which == WHICH_DrcOutputs)
            values[BINDINGS[i].vr] = *(const double *)((const char *)out + BINDINGS[i].offset);
}

/* Every value of one causality finite and inside its declared range, else 1 with the message. */
static int check(const double *values, int causality, char *msg, size_t len)
{
    int vr;
    for (vr = 0; vr < FMU_NVARS; vr++) {
        const Limits *v = &LIMITS[vr];
        double x = values[vr];
        int bad;
        if (v->causality != causality)
            continue;
        bad = !isfinite(x) || ((v->flags & FMU_HAS_LOW) && (x < v->low || ((v->flags & FMU_LOW_OPEN) && x == v->low)))
              || ((v->flags & FMU_HAS_HIGH) && (x > v->high || ((v->flags & FMU_HIGH_OPEN) && x == v->high)));
        if (bad) {
            snprintf(msg, len, "%s = %.17g rejected: must be %s in %s", v->name, x,
                     isfinite(x) ? "a number" : "a finite number", v->range);
            return 1;
        }
    }
    return 0;
}

size_t drc_fast_size(void)
{
    return sizeof(DrcLaw);
}

int drc_fast_nvars(void)
{
    return FMU_NVARS;
}

/* The law of the parameter values (by value reference), at t0: 0, or 1 with a message. */
int drc_fast_init(DrcLaw *law, const double *values, double t0, char *msg, size_t len)
{
    DrcParams p;
    if (check(values, FMU_PARAMETER, msg, len))
        return 1;
    memset(&p, 0, sizeof p);
    copy_in(values, WHICH_DrcParams, &p);
#if DRC_PLAN_INPUT
    {
        int i;                     /* the unused motion law kept well defined, as the FMU does */
        for (i = 0; i < DRC_R; i++)
            p.q_end[i] = p.q_start[i];
        p.t_start = 0.0;
        p.t_motion = 1.0;
        p.profile = 0;
        p.accel_fraction = 0.5;
    }
#endif
    if (drc_check(&p, msg, len))
        return 1;
    drc_init(law, &p, t0);
    return 0;
}

/* The outputs at the latest sample instant into the values. */
int drc_fast_outputs(const DrcLaw *law, double *values, char *msg, size_t len)
{
    DrcOutputs out;
    if (drc_outputs(law, &out, msg, len))
        return 1;
    copy_out(&out, values);
    return 0;
}

/* One communication step: the inputs from the values, the outputs into them. */
int drc_fast_step(DrcLaw *law, double t, double h, double *values, char *msg, size_t len)
{
    DrcInputs in;
    DrcOutputs out;
    if (check(values, FMU_INPUT, msg, len))
        return 1;
    if (!(h > 0.0 && isfinite(h))) {
        snprintf(msg, len, "step size h = %.17g s must be finite and > 0", h);
        return 1;
    }
    if ((t + h - law->t0) / law->p.sample_period - (double)law->n > DRC_MAX_SAMPLES_PER_STEP) {
        snprintf(msg, len, "step size h = %.17g s spans more than %.0e samples of sample_period = %.17g s: "
                 "take shorter steps", h, DRC_MAX_SAMPLES_PER_STEP, law->p.sample_period);
        return 1;
    }
    memset(&in, 0, sizeof in);
    copy_in(values, WHICH_DrcInputs, &in);
    if (drc_step(law, t, h, &in, &out, msg, len))
        return 1;
    copy_out(&out, values);
    return 0;
}
