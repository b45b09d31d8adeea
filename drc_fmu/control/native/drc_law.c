/* The Delayed Reference Control law: see drc_law.h and docs/drc.md; the plan is in drc_plan.c.
 *
 * Every expression mirrors drc_fmu/control/drc.py operation by operation (same association,
 * same libm calls), so that the C FMU and the Python reference agree to round-off; the tests
 * check <= 1e-12 relative.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "drc_law.h"

#include "drc_plan.h"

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
    if (drc_plan_beta(law, l, b, msg, len))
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
    drc_history_reset(law, t0);
#endif
}

int drc_step(DrcLaw *law, double t, double h, const DrcInputs *in, DrcOutputs *out, char *msg, size_t len)
{
    const double *eps = in->strain;
    double w[DRC_R], latched[DRC_R], held[DRC_R], tau, x_end;
    double saved_tau = law->tau, saved_latched[DRC_R], saved_held[DRC_R];
    int64_t n, m, saved_n = law->n;
    int i, j, on_grid, latched_valid, saved_valid = law->latched_valid;
#if DRC_PLAN_INPUT
    DrcHistoryUndo undo;
    if (t < drc_history_latest(law)) {
        snprintf(msg, len, "plan sample at t = %.17g s is before the latest one (%.17g s): time "
                 "must not go backwards", t, drc_history_latest(law));
        return 1;
    }
    drc_history_append(law, t, in->q_plan, in->qd_plan, &undo);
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
    drc_history_undo(law, &undo);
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
    if (drc_plan_at(law, out->l, out->q_ref, out->beta, msg, len))
        return 1;
    rate = law->p.drc_enabled ? law_rate(law, law->tau, out->beta, law->held) : 0.0;
    dl = 1.0 - rate;
    for (i = 0; i < DRC_R; i++)
        out->qd_ref[i] = out->beta[i] * dl;
    return 0;
}
