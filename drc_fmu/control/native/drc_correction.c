/* The reference correction and the strain maps: see drc_correction.h. Every expression mirrors
 * drc_fmu/control/correction.py and strain_maps.py operation by operation.
 */
#include <math.h>

#include "drc_correction.h"
#include "drc_maps.h"

/* ------------------------------------------------------------- the filter */
void drc_correction_coef(DrcCorrectionCoef *c, double wp, double zp, double wh, double dq_rate_max,
                         double dq_fade, double h)
{
    double k = 2.0 / h;
    double a0 = k * k + 2.0 * zp * wp * k + wp * wp;
    c->hp_c = k / (k + wh);
    c->hp_d = (k - wh) / (k + wh);
    c->b0 = -2.0 * zp * wp * wp / a0;
    c->a1 = (2.0 * wp * wp - 2.0 * k * k) / a0;
    c->a2 = (k * k - 2.0 * zp * wp * k + wp * wp) / a0;
    c->step_max = dq_rate_max * h;
    c->fade_now = !(dq_fade > 0.0);
    c->fade_step = c->fade_now ? 0.0 : h / dq_fade;
}

void drc_correction_reset(DrcCorrection *s)
{
    int i, j;
    s->fresh = 1;
    s->authority = 0.0;
    for (i = 0; i < DRC_R; i++) {
        for (j = 0; j < 2; j++)
            s->hp1[i][j] = s->hp2[i][j] = 0.0;
        for (j = 0; j < 4; j++)
            s->lp[i][j] = 0.0;
        s->dq[i] = s->dq_prev[i] = 0.0;
    }
}

void drc_correction_sample(DrcCorrection *s, const DrcCorrectionCoef *c, const double gains[DRC_R][DRC_N],
                           double dq_max, const double *y, double gate)
{
    double lam = s->authority, cap;
    int i, j;
    /* min(gate, lam + step) / max(gate, lam - step) as Python's min and max pick them */
    if (gate > lam) {
        double x = lam + c->fade_step;
        lam = (c->fade_now || !(x < gate)) ? gate : x;
    } else if (gate < lam) {
        double x = lam - c->fade_step;
        lam = (c->fade_now || !(x > gate)) ? gate : x;
    }
    s->authority = lam;
    cap = lam * dq_max;
    for (i = 0; i < DRC_R; i++) {
        double u = gains[i][0] * y[0], v1, v2, z, want, prev, delta;
        double *hp1 = s->hp1[i], *hp2 = s->hp2[i], *lp = s->lp[i];
        for (j = 1; j < DRC_N; j++)
            u += gains[i][j] * y[j];
        if (s->fresh)
            hp1[0] = u;                              /* settled on the first reading: no kick */
        v1 = c->hp_c * (u - hp1[0]) + c->hp_d * hp1[1];
        v2 = c->hp_c * (v1 - hp2[0]) + c->hp_d * hp2[1];
        z = c->b0 * (v2 + 2.0 * lp[0] + lp[1]) - c->a1 * lp[2] - c->a2 * lp[3];
        want = z > cap ? cap : (z < -cap ? -cap : z);
        prev = s->dq[i];
        delta = want - prev;
        if (delta > c->step_max)
            delta = c->step_max;
        else if (delta < -c->step_max)
            delta = -c->step_max;
        hp1[0] = u;
        hp1[1] = v1;
        hp2[0] = v1;
        hp2[1] = v2;
        lp[1] = lp[0];
        lp[0] = v2;
        lp[3] = lp[2];
        lp[2] = z;                                   /* the filter's own output: limits never feed back */
        s->dq_prev[i] = prev;
        s->dq[i] = prev + delta;
    }
    s->fresh = 0;
}

/* --------------------------------------------------------------- the maps */
int drc_maps_points(void)
{
    return DRC_MAP_N;
}

const char *drc_maps_source(void)
{
    return DRC_MAP_SOURCE;
}

#if DRC_MAP_N > 0
double drc_maps_low(void)
{
    return DRC_MAP_X_LOW;
}

double drc_maps_high(void)
{
    return DRC_MAP_X_HIGH;
}

int drc_maps_contain(double x)
{
    return DRC_MAP_N == 1 || (DRC_MAP_X_LOW <= x && x <= DRC_MAP_X_HIGH);
}

/* (i, f): x sits a fraction f of the way from grid point i to i + 1, clamped (StrainMaps.cell). */
static void cell(double x, int *i, double *f)
{
    double pos;
    *i = 0;
    *f = 0.0;
    if (DRC_MAP_N == 1)
        return;
    pos = (x - DRC_MAP_X_LOW) / (DRC_MAP_X_HIGH - DRC_MAP_X_LOW) * (double)(DRC_MAP_N - 1);
    if (!(pos > 0.0))
        return;
    if (pos >= (double)(DRC_MAP_N - 1)) {
        *i = DRC_MAP_N - 2;
        *f = 1.0;
        return;
    }
    *i = (int)pos;
    *f = pos - (double)*i;
}

void drc_maps_quasi_static(double x, const double *qdd, const double *qd, double *out)
{
    int i, j, k, next;
    double f;
    cell(x, &i, &f);
    next = i + 1 < DRC_MAP_N ? i + 1 : DRC_MAP_N - 1;
    for (j = 0; j < DRC_N; j++) {
        double s0 = DRC_MAP_STATIC[i][j];
        double v = s0 + f * (DRC_MAP_STATIC[next][j] - s0);
        for (k = 0; k < DRC_R; k++) {
            double a0 = DRC_MAP_ACCEL[i][j][k], b0 = DRC_MAP_SPEED2[i][j][k];
            double da = DRC_MAP_ACCEL[next][j][k] - a0, db = DRC_MAP_SPEED2[next][j][k] - b0;
            v += (a0 + f * da) * qdd[k] + (b0 + f * db) * (qd[k] * qd[k]);
        }
        out[j] = v;
    }
}
#else
double drc_maps_low(void)
{
    return -INFINITY;
}

double drc_maps_high(void)
{
    return INFINITY;
}

int drc_maps_contain(double x)
{
    (void)x;
    return 1;
}

void drc_maps_quasi_static(double x, const double *qdd, const double *qd, double *out)
{
    int j;
    (void)x;
    (void)qdd;
    (void)qd;
    for (j = 0; j < DRC_N; j++)
        out[j] = 0.0;
}
#endif
