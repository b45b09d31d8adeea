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

#define DRC_PI 3.141592653589793               /* math.pi */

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
    {
        /* the correction's corners below the Nyquist frequency (DRCParameters.errors) */
        double nyquist = DRC_PI / p->sample_period;
        const char *names[2] = {"dq_wp", "dq_wh"};
        double values[2];
        values[0] = p->dq_wp;
        values[1] = p->dq_wh;
        for (i = 0; i < 2; i++)
            if (!(values[i] < nyquist)) {
                snprintf(msg, len, "%s = %.17g rad/s rejected: must be below the Nyquist frequency "
                         "pi / sample_period = %.6g rad/s", names[i], values[i], nyquist);
                return 1;
            }
    }
    if (drc_maps_points() > 1) {
        /* the plan's end points where the mechanism model (its maps) is valid (DRCParameters._map_errors) */
        const char *name = "q_start";
        double value = p->q_start[0];
        int bad = !drc_maps_contain(value);
#if !DRC_PLAN_INPUT
        if (!bad && !drc_maps_contain(p->q_end[0])) {
            name = "q_end";
            value = p->q_end[0];
            bad = 1;
        }
#endif
        if (bad) {
            snprintf(msg, len, "%s%s = %.17g rad rejected: must be in [%g, %g], the posture range of the "
                     "mechanism model (%s)", name, DRC_R > 1 ? "_<first actuator>" : "", value,
                     drc_maps_low(), drc_maps_high(), drc_maps_source());
            return 1;
        }
    }
    return 0;
}

/* The impulses of the built-in plan's shaper (shapers.plan_shaper: zv, zvd, ei_closed_form). */
static void shaper_pulses(DrcLaw *law, const DrcParams *p)
{
    double zeta = p->shaper_zeta, root, k, period, d, v, total;
    law->pulses = 0;
    if (p->shaper == 0)
        return;
    root = sqrt(1.0 - zeta * zeta);
    k = exp(-zeta * DRC_PI / root);
    period = 2.0 * DRC_PI / (p->shaper_omega * root);
    law->pulse_t[0] = 0.0;
    law->pulse_t[1] = 0.5 * period;
    law->pulse_t[2] = period;
    if (p->shaper == 1) {                        /* ZV */
        law->pulses = 2;
        law->pulse_a[0] = 1.0 / (1.0 + k);
        law->pulse_a[1] = k / (1.0 + k);
        return;
    }
    law->pulses = 3;
    if (p->shaper == 2) {                        /* ZVD */
        d = (1.0 + k) * (1.0 + k);
        law->pulse_a[0] = 1.0 / d;
        law->pulse_a[1] = 2.0 * k / d;
        law->pulse_a[2] = k * k / d;
        return;
    }
    v = p->shaper_v_tol;                          /* EI in closed form */
    law->pulse_a[0] = 0.25 * (1.0 + v);
    law->pulse_a[1] = 0.5 * (1.0 - v) * k;
    law->pulse_a[2] = 0.25 * (1.0 + v) * k * k;
    total = law->pulse_a[0] + law->pulse_a[1] + law->pulse_a[2];
    law->pulse_a[0] = law->pulse_a[0] / total;
    law->pulse_a[1] = law->pulse_a[1] / total;
    law->pulse_a[2] = law->pulse_a[2] / total;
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
#if DRC_PLAN_INPUT
    law->pulses = 0;
#else
    shaper_pulses(law, p);
#endif
    law->t_end = p->t_start + p->t_motion + (law->pulses ? law->pulse_t[law->pulses - 1] : 0.0);
    law->needs_y = drc_maps_points() > 0 && (p->drc_strain || p->dq_enabled);
    drc_correction_coef(&law->coef, p->dq_wp, p->dq_zp, p->dq_wh, p->dq_rate_max, p->dq_fade,
                        p->sample_period);
    drc_correction_reset(&law->corr);
    law->t0 = t0;
    law->n = 0;
    law->tau = 0.0;
    law->latched_valid = 0;
    for (i = 0; i < DRC_R; i++)
        law->held[i] = 0.0;
    for (j = 0; j < DRC_N; j++)
        law->held_y[j] = 0.0;
#if DRC_PLAN_INPUT
    drc_history_reset(law, t0);
#endif
}

/* y = eps - s(x) - a(x) qdd - b(x) beta^2 at t_n (DelayedReferenceControl._dynamic_strain). */
static int dynamic_strain(const DrcLaw *law, int64_t n, double tau, const DrcInputs *in, double *y,
                          char *msg, size_t len)
{
    double l, q[DRC_R], beta[DRC_R], acc[DRC_R], expected[DRC_N], x;
    int j;
    if (drc_maps_points() == 0) {
        memcpy(y, in->strain, sizeof(double) * DRC_N);
        return 0;
    }
    l = law->t0 + (double)n * law->p.sample_period - tau;
    if (drc_plan_at(law, l, q, beta, msg, len) || drc_plan_accel(law, l, acc, msg, len))
        return 1;
    if (law->p.map_angle)
        x = in->q_meas[0];
    else
        x = law->p.dq_enabled ? q[0] + law->corr.dq[0] : q[0];
    drc_maps_quasi_static(x, acc, beta, expected);
    for (j = 0; j < DRC_N; j++)
        y[j] = in->strain[j] - expected[j];
    return 0;
}

/* One sample from t_n with the inputs held (DelayedReferenceControl._sample): tau at t_n+1, the
 * correction advanced, w and y of the sample into held and held_y. */
static int sample(DrcLaw *law, int64_t n, double *tau, const DrcInputs *in, int last, double *held,
                  double *held_y, char *msg, size_t len)
{
    double y[DRC_N], w[DRC_R];
    const double *source;
    int i, j;
    if (last || law->needs_y) {
        if (dynamic_strain(law, n, *tau, in, y, msg, len))
            return 1;
    } else {
        memcpy(y, in->strain, sizeof y);
    }
    source = law->p.drc_strain ? y : in->strain;
    for (i = 0; i < DRC_R; i++) {               /* w = A eps, left to right */
        double acc = law->A[i][0] * source[0];
        for (j = 1; j < DRC_N; j++)
            acc += law->A[i][j] * source[j];
        w[i] = acc;
    }
    if (rk4(law, n, *tau, w, tau, msg, len))
        return 1;
    if (law->p.dq_enabled)
        drc_correction_sample(&law->corr, &law->coef, (const double (*)[DRC_N])law->p.dq_gain,
                              law->p.dq_max, y, in->dq_gate);
    memcpy(held, w, sizeof w);
    memcpy(held_y, y, sizeof y);
    return 0;
}

int drc_step(DrcLaw *law, double t, double h, const DrcInputs *in, DrcOutputs *out, char *msg, size_t len)
{
    double held[DRC_R], held_y[DRC_N], tau, x_end;
    double saved_tau = law->tau, saved_held[DRC_R], saved_held_y[DRC_N];
    DrcInputs latched, saved_latched = law->latched;
    DrcCorrection saved_corr = law->corr;
    int64_t n, m, saved_n = law->n;
    int on_grid, latched_valid, saved_valid = law->latched_valid;
#if DRC_PLAN_INPUT
    DrcHistoryUndo undo;
    if (t < drc_history_latest(law)) {
        snprintf(msg, len, "plan sample at t = %.17g s is before the latest one (%.17g s): time "
                 "must not go backwards", t, drc_history_latest(law));
        return 1;
    }
    drc_history_append(law, t, in->q_plan, in->qd_plan, &undo);
#endif
    memcpy(saved_held, law->held, sizeof saved_held);
    memcpy(saved_held_y, law->held_y, sizeof saved_held_y);
    x_end = (t + h - law->t0) / law->p.sample_period;
    m = (int64_t)floor(x_end + 1e-6);            /* snap to the grid within 1e-6 samples */
    on_grid = fabs(x_end - nearbyint(x_end)) <= 1e-6;
    n = law->n;
    tau = law->tau;
    latched_valid = law->latched_valid;
    latched = law->latched;
    memcpy(held, law->held, sizeof held);
    memcpy(held_y, law->held_y, sizeof held_y);
    if (!latched_valid && (double)n < x_end - 1e-6) {
        latched = *in;                           /* t_n is the start of this step */
        latched_valid = 1;
    }
    while (n < m) {
        if (sample(law, n, &tau, &latched, n == m - 1, held, held_y, msg, len))
            goto failed;
        n++;
        if (n < m || !on_grid) {
            latched = *in;
            latched_valid = 1;
        } else {
            latched_valid = 0;
        }
    }
    law->n = n;
    law->tau = tau;
    law->latched_valid = latched_valid;
    law->latched = latched;
    memcpy(law->held, held, sizeof held);
    memcpy(law->held_y, held_y, sizeof held_y);
    if (drc_outputs(law, out, msg, len))
        goto failed;
    return 0;

failed:                                          /* a failed step changes nothing */
    law->n = saved_n;
    law->tau = saved_tau;
    law->latched_valid = saved_valid;
    law->latched = saved_latched;
    law->corr = saved_corr;
    memcpy(law->held, saved_held, sizeof saved_held);
    memcpy(law->held_y, saved_held_y, sizeof saved_held_y);
#if DRC_PLAN_INPUT
    drc_history_undo(law, &undo);
#endif
    return 1;
}

int drc_outputs(const DrcLaw *law, DrcOutputs *out, char *msg, size_t len)
{
    double t = law->t0 + (double)law->n * law->p.sample_period;
    double rate, dl;
    int i, j;
    out->tau = law->tau;
    out->l = t - law->tau;
    if (drc_plan_at(law, out->l, out->q_ref, out->beta, msg, len))
        return 1;
    rate = law->p.drc_enabled ? law_rate(law, law->tau, out->beta, law->held) : 0.0;
    dl = 1.0 - rate;
    for (i = 0; i < DRC_R; i++) {
        out->qd_ref[i] = out->beta[i] * dl;
        out->dq[i] = 0.0;
        if (law->p.dq_enabled) {
            out->dq[i] = law->corr.dq[i];
            out->q_ref[i] = out->q_ref[i] + law->corr.dq[i];
            out->qd_ref[i] = out->qd_ref[i] + (law->corr.dq[i] - law->corr.dq_prev[i]) / law->p.sample_period;
        }
    }
    for (j = 0; j < DRC_N; j++)
        out->strain_dyn[j] = law->held_y[j];
    return 0;
}
