/* The Delayed Reference Control law: see drc_law.h and docs/drc.md.
 *
 * Every expression mirrors drc_fmu/control/drc.py, motion.py and plan_history.py
 * operation by operation (same association, same libm calls), so that the C FMU and
 * the Python reference agree to round-off; the tests check <= 1e-12 relative.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "drc_law.h"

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
        double u2 = u * u;
        *s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2);
        *ds = 30.0 * u2 * pow(1.0 - u, 2.0);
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
#endif

#if DRC_PLAN_INPUT
/* ---------------------------------------------------------- the plan history */
#define H_RING (DRC_HISTORY + 1)
#define H_AT(law, k) (((law)->h_first + (k)) % H_RING)   /* ring slot of the k-th oldest sample */

/* What an append changed (PlanHistory.append's token). */
typedef struct {
    int first, count, dropped;
    double q[DRC_R], qd[DRC_R];
} HistoryUndo;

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

static void history_reset(DrcLaw *law, double t0)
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
static void history_append(DrcLaw *law, double t, const double *q, const double *qd, HistoryUndo *undo)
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

static void history_undo(DrcLaw *law, const HistoryUndo *undo)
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

/* beta of every joint at l: returns 0, or 1 (planner mode, before the buffer). */
static int plan_beta(const DrcLaw *law, double l, double *beta, char *msg, size_t len)
{
#if DRC_PLAN_INPUT
    return plan_sample(law, l, NULL, beta, msg, len);
#else
    int i;
    (void)msg;
    (void)len;
    for (i = 0; i < DRC_R; i++)
        beta[i] = joint_beta(law, i, l);
    return 0;
#endif
}

static int plan_at(const DrcLaw *law, double l, double *q, double *beta, char *msg, size_t len)
{
#if DRC_PLAN_INPUT
    return plan_sample(law, l, q, beta, msg, len);
#else
    int i;
    (void)msg;
    (void)len;
    for (i = 0; i < DRC_R; i++)
        joint_at(law, i, l, &q[i], &beta[i]);
    return 0;
#endif
}

/* ------------------------------------------------------------------- the law */

/* dtau/dt for beta b and held w (DelayedReferenceControl._law). */
static double law_rate(const DrcLaw *law, double tau, const double *b, const double *w)
{
    double num = b[0] * w[0];
    double den = b[0] * b[0] * law->p.C[0][0];
    int i, j;
    for (i = 0; i < DRC_R; i++) {
        if (i)
            num += b[i] * w[i];
        for (j = 0; j < DRC_R; j++)
            if (i || j)
                den += b[i] * b[j] * law->p.C[i][j];
    }
    den += law->p.psi;
    return -law->p.I_cut * tau - (den > 0.0 ? num / den : 0.0);
}

static int rate_at(const DrcLaw *law, double l, double tau, const double *w, double *rate,
                   char *msg, size_t len)
{
    double b[DRC_R];
    if (plan_beta(law, l, b, msg, len))
        return 1;
    *rate = law_rate(law, tau, b, w);
    return 0;
}

/* One RK4 sample from t_n with w held (DelayedReferenceControl._rk4). */
static int rk4(const DrcLaw *law, int64_t n, double tau, const double *w, double *out,
               char *msg, size_t len)
{
    double h = law->p.sample_period;
    double t = law->t0 + (double)n * h;
    double l = t - tau;
    double half, k1, k2, k3, k4, x;
    if (!law->p.drc_enabled) {
        *out = tau;
        return 0;
    }
#if !DRC_PLAN_INPUT
    /* outside the motion beta = 0 at all four stages: the leak alone */
    if ((tau == 0.0 && l + h <= law->p.t_start) || (l >= law->t_end && 1.0 + law->p.I_cut * tau > 0.0)) {
        *out = tau * law->decay;
        return 0;
    }
#endif
    half = 0.5 * h;
    if (rate_at(law, l, tau, w, &k1, msg, len))
        return 1;
    x = tau + half * k1;
    if (rate_at(law, t + half - x, x, w, &k2, msg, len))
        return 1;
    x = tau + half * k2;
    if (rate_at(law, t + half - x, x, w, &k3, msg, len))
        return 1;
    x = tau + h * k3;
    if (rate_at(law, t + h - x, x, w, &k4, msg, len))
        return 1;
    *out = tau + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    return 0;
}

/* -------------------------------------------------------------- public API */

int drc_check(const DrcParams *p, char *msg, size_t len)
{
    /* C + tol I must admit a Cholesky factor (parameters._semidefinite) */
    double L[DRC_R][DRC_R], big = 1.0, tol;
    int i, j, m;
    for (i = 0; i < DRC_R; i++)
        for (j = 0; j < DRC_R; j++) {
            if (p->C[i][j] != p->C[j][i]) {
                snprintf(msg, len, "C[%d,%d] = %.17g differs from C[%d,%d] = %.17g: C must be "
                         "symmetric positive semi-definite (it is M_ER^T Omega M_ER)",
                         i + 1, j + 1, p->C[i][j], j + 1, i + 1, p->C[j][i]);
                return 1;
            }
            if (fabs(p->C[i][j]) > big)
                big = fabs(p->C[i][j]);
        }
    tol = 1e-12 * big;
    for (j = 0; j < DRC_R; j++) {
        double d = p->C[j][j] + tol;
        for (m = 0; m < j; m++)
            d -= L[j][m] * L[j][m];
        if (!(d > 0.0)) {
            snprintf(msg, len, "C must be symmetric positive semi-definite (it is M_ER^T Omega "
                     "M_ER); C[%d,%d] = %.17g makes it indefinite", j + 1, j + 1, p->C[j][j]);
            return 1;
        }
        L[j][j] = sqrt(d);
        for (i = j + 1; i < DRC_R; i++) {
            double s = p->C[i][j];
            for (m = 0; m < j; m++)
                s -= L[i][m] * L[j][m];
            L[i][j] = s / L[j][j];
        }
    }
#if !DRC_PLAN_INPUT
    if (p->drc_enabled) {
        int moves = 0;
        for (i = 0; i < DRC_R; i++)
            moves |= p->q_end[i] != p->q_start[i];
        if (!moves) {
            snprintf(msg, len, "q_end = q_start = %.17g rad with drc_enabled: the planned velocity "
                     "beta is 0 everywhere, so the DRC cannot act; choose q_end != q_start or "
                     "drc_enabled = false", p->q_start[0]);
            return 1;
        }
    }
#endif
    return 0;
}

void drc_init(DrcLaw *law, const DrcParams *p, double t0)
{
    int i, j;
    double x;
    memset(law, 0, sizeof *law);
    law->p = *p;
    for (i = 0; i < DRC_R; i++)
        for (j = 0; j < DRC_N; j++)
            law->A[i][j] = p->A_dir[i][j] * p->k[j];
    x = p->I_cut * p->sample_period;
    law->decay = 1.0 - x + x * x / 2.0 - pow(x, 3.0) / 6.0 + pow(x, 4.0) / 24.0;
    for (i = 0; i < DRC_R; i++) {
        DrcJoint *jt = &law->joint[i];
        double a = p->accel_fraction;
        jt->q_start = p->q_start[i];
        jt->q_end = p->q_end[i];
        jt->dq = p->q_end[i] - p->q_start[i];
        jt->a = a;
        jt->vmax = 1.0 / (1.0 - a);
        jt->amax = 1.0 / (a * (1.0 - a));
        jt->scale = jt->dq / p->t_motion;
        jt->k_acc = jt->scale * jt->amax;
        jt->k_cruise = jt->scale * jt->vmax;
    }
    law->t_end = p->t_start + p->t_motion;
    law->t0 = t0;
    law->n = 0;
    law->tau = 0.0;
    law->latched_valid = 0;
    for (i = 0; i < DRC_R; i++)
        law->held[i] = 0.0;
#if DRC_PLAN_INPUT
    history_reset(law, t0);
#endif
}

int drc_step(DrcLaw *law, double t, double h, const double *eps, const double *q_plan,
             const double *qd_plan, DrcOutputs *out, char *msg, size_t len)
{
    double w[DRC_R], latched[DRC_R], held[DRC_R], tau, x_end;
    double saved_tau = law->tau, saved_latched[DRC_R], saved_held[DRC_R];
    int64_t n, m, saved_n = law->n;
    int i, j, on_grid, latched_valid, saved_valid = law->latched_valid;
#if DRC_PLAN_INPUT
    HistoryUndo undo;
    if (t < law->ht[H_AT(law, law->h_count - 1)]) {
        snprintf(msg, len, "plan sample at t = %.17g s is before the latest one (%.17g s): time "
                 "must not go backwards", t, law->ht[H_AT(law, law->h_count - 1)]);
        return 1;
    }
    history_append(law, t, q_plan, qd_plan, &undo);
#else
    (void)q_plan;
    (void)qd_plan;
#endif
    memcpy(saved_latched, law->latched, sizeof saved_latched);
    memcpy(saved_held, law->held, sizeof saved_held);
    for (i = 0; i < DRC_R; i++) {
        double acc = law->A[i][0] * eps[0];
        for (j = 1; j < DRC_N; j++)
            acc += law->A[i][j] * eps[j];
        w[i] = acc;
    }
    x_end = (t + h - law->t0) / law->p.sample_period;
    m = (int64_t)floor(x_end + 1e-6);            /* snap to the grid within 1e-6 samples */
    on_grid = fabs(x_end - nearbyint(x_end)) <= 1e-6;
    n = law->n;
    tau = law->tau;
    latched_valid = law->latched_valid;
    memcpy(latched, law->latched, sizeof latched);
    memcpy(held, law->held, sizeof held);
    if (!latched_valid && (double)n < x_end - 1e-6) {
        memcpy(latched, w, sizeof latched);      /* t_n is the start of this step */
        latched_valid = 1;
    }
    while (n < m) {
        memcpy(held, latched, sizeof held);
        if (rk4(law, n, tau, held, &tau, msg, len))
            goto failed;
        n++;
        if (n < m || !on_grid) {
            memcpy(latched, w, sizeof latched);
            latched_valid = 1;
        } else {
            latched_valid = 0;
        }
    }
    law->n = n;
    law->tau = tau;
    law->latched_valid = latched_valid;
    memcpy(law->latched, latched, sizeof latched);
    memcpy(law->held, held, sizeof held);
    if (drc_outputs(law, out, msg, len))
        goto failed;
    return 0;

failed:                                          /* a failed step changes nothing */
    law->n = saved_n;
    law->tau = saved_tau;
    law->latched_valid = saved_valid;
    memcpy(law->latched, saved_latched, sizeof saved_latched);
    memcpy(law->held, saved_held, sizeof saved_held);
#if DRC_PLAN_INPUT
    history_undo(law, &undo);
#endif
    return 1;
}

int drc_outputs(const DrcLaw *law, DrcOutputs *out, char *msg, size_t len)
{
    double t = law->t0 + (double)law->n * law->p.sample_period;
    double rate, dl;
    int i;
    out->tau = law->tau;
    out->l = t - law->tau;
    if (plan_at(law, out->l, out->q_ref, out->beta, msg, len))
        return 1;
    rate = law->p.drc_enabled ? law_rate(law, law->tau, out->beta, law->held) : 0.0;
    dl = 1.0 - rate;
    for (i = 0; i < DRC_R; i++)
        out->qd_ref[i] = out->beta[i] * dl;
    return 0;
}
