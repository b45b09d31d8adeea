/* The plan of the DRC law (drc_plan.h): the built-in normalized motion law, or the history of
 * the user's planner (planner-input mode). The C twin of drc_fmu/control/motion.py and
 * drc_fmu/control/plan_history.py, operation by operation.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "drc_plan.h"

#define TWO_PI 6.283185307179586   /* 2 * math.pi */

/* ------------------------------------------------------------------ the plan */

#if !DRC_PLAN_INPUT   /* the built-in plan */
/* Shape s(u) and s'(u) for 0 < u < 1 (motion._shape_scalar). */
static void shape(int kind, double u, double a, double vmax, double amax, double *s, double *ds)
{
    if (kind == 0) {
        if (u < a) {
            *s = 0.5 * amax * u * u;
            *ds = amax * u;
        } else if (u > 1.0 - a) {
            double w = 1.0 - u;
            *s = 1.0 - 0.5 * amax * w * w;
            *ds = amax * w;
        } else {
            *s = 0.5 * amax * a * a + vmax * (u - a);
            *ds = vmax;
        }
    } else if (kind == 1) {
        double u2 = u * u, w = 1.0 - u;      /* squares as products, as in motion.py */
        *s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2);
        *ds = 30.0 * u2 * (w * w);
    } else {
        *s = u - sin(TWO_PI * u) / TWO_PI;
        *ds = 1.0 - cos(TWO_PI * u);
    }
}

/* Position and velocity of one joint at l (MotionLaw.at). */
static void joint_at(const DrcLaw *law, int i, double l, double *q, double *beta)
{
    const DrcJoint *j = &law->joint[i];
    double u = (l - law->p.t_start) / law->p.t_motion, s, ds;
    if (u <= 0.0) {
        *q = j->q_start;
        *beta = 0.0;
    } else if (u >= 1.0) {
        *q = j->q_end;
        *beta = 0.0;
    } else {
        shape(law->p.profile, u, j->a, j->vmax, j->amax, &s, &ds);
        *q = j->q_start + j->dq * s;
        *beta = j->dq * ds / law->p.t_motion;
    }
}

/* beta of one joint at l: the RK4 stages' path (MotionLaw.velocity_function). */
static double joint_beta(const DrcLaw *law, int i, double l)
{
    const DrcJoint *j = &law->joint[i];
    double u = (l - law->p.t_start) / law->p.t_motion, s, ds;
    if (u <= 0.0 || u >= 1.0)
        return 0.0;
    if (law->p.profile == 0) {
        if (u < j->a)
            return j->k_acc * u;
        if (u > 1.0 - j->a)
            return j->k_acc * (1.0 - u);
        return j->k_cruise;
    }
    shape(law->p.profile, u, 0.0, 0.0, 0.0, &s, &ds);
    return j->scale * ds;
}

/* d2q/dl2 of one joint at l (MotionLaw.acceleration_at). */
static double joint_accel(const DrcLaw *law, int i, double l)
{
    const DrcJoint *j = &law->joint[i];
    double u = (l - law->p.t_start) / law->p.t_motion, dds;
    if (u <= 0.0 || u >= 1.0)
        return 0.0;
    if (law->p.profile == 0)
        dds = u < j->a ? j->amax : (u > 1.0 - j->a ? -j->amax : 0.0);
    else if (law->p.profile == 1)
        dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u);
    else
        dds = TWO_PI * sin(TWO_PI * u);
    return j->dq * dds / (law->p.t_motion * law->p.t_motion);
}
#endif

#if DRC_PLAN_INPUT
/* ---------------------------------------------------------- the plan history */
#define H_RING (DRC_HISTORY + 1)   /* the spare slot keeps a dropped sample until the step succeeds */
#define H_AT(law, k) (((law)->h_first + (k)) % H_RING)   /* ring slot of the k-th oldest sample */

double drc_history_latest(const DrcLaw *law)
{
    return law->ht[H_AT(law, law->h_count - 1)];
}

/* Logical index of the sample starting the segment of l: -1 before the first,
 * h_count - 1 at or after the latest; -2 before the oldest kept (an error). */
static int segment(const DrcLaw *law, double l)
{
    int lo = 0, hi = law->h_count - 1;
    if (l >= law->ht[H_AT(law, hi)])
        return hi;
    if (l < law->ht[H_AT(law, 0)])
        return law->h_dropped ? -2 : -1;
    while (hi - lo > 1) {                   /* ht[lo] <= l < ht[hi] */
        int mid = (lo + hi) / 2;
        if (law->ht[H_AT(law, mid)] <= l)
            lo = mid;
        else
            hi = mid;
    }
    return lo;
}

static int history_error(const DrcLaw *law, double l, char *msg, size_t len)
{
    snprintf(msg, len, "the law needs the plan at l = %.17g s, %.6g s before the oldest sample "
             "kept (history = %d samples): the delay tau outgrew the buffer; build the "
             "controller with a larger history", l, law->ht[H_AT(law, 0)] - l, DRC_HISTORY);
    return 1;
}

/* q (if wanted) and beta of the plan at l (PlanHistory.at / beta). */
static int plan_sample(const DrcLaw *law, double l, double *q, double *beta, char *msg, size_t len)
{
    int k = segment(law, l), i;
    if (k == -2)
        return history_error(law, l, msg, len);
    if (k == -1) {
        int a = H_AT(law, 0);
        for (i = 0; i < DRC_R; i++) {
            if (q)
                q[i] = law->hq[a][i];
            beta[i] = 0.0;
        }
    } else if (k == law->h_count - 1) {
        int a = H_AT(law, k);
        double d = l - law->ht[a];
        for (i = 0; i < DRC_R; i++) {
            if (q)
                q[i] = law->hq[a][i] + law->hqd[a][i] * d;
            beta[i] = law->hqd[a][i];
        }
    } else {
        int a = H_AT(law, k), b = H_AT(law, k + 1);
        double ta = law->ht[a], tb = law->ht[b];
        double dt = tb - ta;
        double s = (l - ta) / dt;
        double s2 = s * s;
        double d00 = (6.0 * s2 - 6.0 * s) / dt;
        double d10 = 3.0 * s2 - 4.0 * s + 1.0;
        double d11 = 3.0 * s2 - 2.0 * s;
        for (i = 0; i < DRC_R; i++)
            beta[i] = d00 * (law->hq[a][i] - law->hq[b][i]) + d10 * law->hqd[a][i] + d11 * law->hqd[b][i];
        if (q) {
            double s3 = s2 * s;
            double h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
            double h10 = (s3 - 2.0 * s2 + s) * dt;
            double h01 = 3.0 * s2 - 2.0 * s3;
            double h11 = (s3 - s2) * dt;
            for (i = 0; i < DRC_R; i++)
                q[i] = h00 * law->hq[a][i] + h10 * law->hqd[a][i] + h01 * law->hq[b][i]
                       + h11 * law->hqd[b][i];
        }
    }
    return 0;
}

/* d2q_plan/dl2 at l (PlanHistory.accel): the Hermite segment's second derivative, 0 outside. */
static int plan_accel(const DrcLaw *law, double l, double *acc, char *msg, size_t len)
{
    int k = segment(law, l), i;
    if (k == -2)
        return history_error(law, l, msg, len);
    if (k == -1 || k == law->h_count - 1) {
        for (i = 0; i < DRC_R; i++)
            acc[i] = 0.0;
    } else {
        int a = H_AT(law, k), b = H_AT(law, k + 1);
        double ta = law->ht[a], tb = law->ht[b];
        double dt = tb - ta;
        double s = (l - ta) / dt;
        double e00 = (12.0 * s - 6.0) / (dt * dt);
        double e10 = (6.0 * s - 4.0) / dt;
        double e11 = (6.0 * s - 2.0) / dt;
        for (i = 0; i < DRC_R; i++)
            acc[i] = e00 * (law->hq[a][i] - law->hq[b][i]) + e10 * law->hqd[a][i] + e11 * law->hqd[b][i];
    }
    return 0;
}

void drc_history_reset(DrcLaw *law, double t0)
{
    int i;
    law->h_first = 0;
    law->h_count = 1;
    law->h_dropped = 0;
    law->ht[0] = t0;
    for (i = 0; i < DRC_R; i++) {
        law->hq[0][i] = law->p.q_start[i];
        law->hqd[0][i] = 0.0;
    }
}

/* PlanHistory.append, recording in *undo what it changes. */
void drc_history_append(DrcLaw *law, double t, const double *q, const double *qd, DrcHistoryUndo *undo)
{
    int last = H_AT(law, law->h_count - 1), slot, i;
    undo->first = law->h_first;
    undo->count = law->h_count;
    undo->dropped = law->h_dropped;
    memcpy(undo->q, law->hq[last], sizeof undo->q);
    memcpy(undo->qd, law->hqd[last], sizeof undo->qd);
    if (t == law->ht[last]) {
        slot = last;
    } else {
        slot = H_AT(law, law->h_count);         /* the spare slot: no sample is overwritten */
        law->ht[slot] = t;
        if (law->h_count == DRC_HISTORY) {
            law->h_first = (law->h_first + 1) % H_RING;
            law->h_dropped = 1;
        } else {
            law->h_count++;
        }
    }
    for (i = 0; i < DRC_R; i++) {
        law->hq[slot][i] = q[i];
        law->hqd[slot][i] = qd[i];
    }
}

void drc_history_undo(DrcLaw *law, const DrcHistoryUndo *undo)
{
    int last;
    law->h_first = undo->first;
    law->h_count = undo->count;
    law->h_dropped = undo->dropped;
    last = H_AT(law, law->h_count - 1);
    memcpy(law->hq[last], undo->q, sizeof undo->q);
    memcpy(law->hqd[last], undo->qd, sizeof undo->qd);
}
#endif

#if !DRC_PLAN_INPUT
/* One joint's value of the built-in plan's law `f` at l, through the shaper: sum_k a_k f(l - t_k)
 * (summed in pulse order, as BuiltinPlan does), or f(l) when the plan is not shaped. */
static double shaped(const DrcLaw *law, int i, double l, double (*f)(const DrcLaw *, int, double))
{
    double sum = 0.0;
    int k;
    if (!law->pulses)
        return f(law, i, l);
    for (k = 0; k < law->pulses; k++)
        sum += law->pulse_a[k] * f(law, i, l - law->pulse_t[k]);
    return sum;
}
#endif

/* beta of every joint at l: returns 0, or 1 (planner mode, before the buffer). The built-in
 * plan's shaper: beta = sum_k a_k beta_law(l - t_k) (BuiltinPlan.beta). */
int drc_plan_beta(const DrcLaw *law, double l, double *beta, char *msg, size_t len)
{
#if DRC_PLAN_INPUT
    return plan_sample(law, l, NULL, beta, msg, len);
#else
    int i;
    (void)msg;
    (void)len;
    for (i = 0; i < DRC_R; i++)
        beta[i] = shaped(law, i, l, joint_beta);
    return 0;
#endif
}

int drc_plan_at(const DrcLaw *law, double l, double *q, double *beta, char *msg, size_t len)
{
#if DRC_PLAN_INPUT
    return plan_sample(law, l, q, beta, msg, len);
#else
    int i, k;
    (void)msg;
    (void)len;
    for (i = 0; i < DRC_R; i++) {
        double qk, bk;
        if (!law->pulses) {
            joint_at(law, i, l, &q[i], &beta[i]);
            continue;
        }
        q[i] = beta[i] = 0.0;
        for (k = 0; k < law->pulses; k++) {
            joint_at(law, i, l - law->pulse_t[k], &qk, &bk);
            q[i] += law->pulse_a[k] * qk;
            beta[i] += law->pulse_a[k] * bk;
        }
    }
    return 0;
#endif
}

int drc_plan_accel(const DrcLaw *law, double l, double *acc, char *msg, size_t len)
{
#if DRC_PLAN_INPUT
    return plan_accel(law, l, acc, msg, len);
#else
    int i;
    (void)msg;
    (void)len;
    for (i = 0; i < DRC_R; i++)
        acc[i] = shaped(law, i, l, joint_accel);
    return 0;
#endif
}
