/* The reference correction dq and the strain maps it reads: the C twin of
 * drc_fmu/control/correction.py and drc_fmu/control/strain_maps.py (docs/drc.md), operation by
 * operation (compile with -ffp-contract=off).
 *
 *   y    = eps - s(x) - a(x) qdd - b(x) qd^2          (the maps of drc_maps.h, at posture x)
 *   u_i  = sum_j dq_gain_ij y_j
 *   dq_i = C(z) u_i, C(s) = -2 zp wp^2 s^2 / ((s + wh)^2 (s^2 + 2 zp wp s + wp^2)), Tustin,
 *
 * then the cap lambda dq_max, the rate cap dq_rate_max, the authority lambda following the gate
 * input at 1/dq_fade per second. The state lives in DrcLaw (drc_law.h).
 */
#ifndef DRC_CORRECTION_H
#define DRC_CORRECTION_H

#include "drc_config.h"

/* The correction's state (a plain struct: copied with the law's state). */
typedef struct {
    int fresh;                     /* the next sample settles the high-pass on its input */
    double authority;              /* lambda in [0, 1] */
    double hp1[DRC_R][2];          /* (u_n-1, v1_n-1) */
    double hp2[DRC_R][2];          /* (v1_n-1, v2_n-1) */
    double lp[DRC_R][4];           /* (v2_n-1, v2_n-2, z_n-1, z_n-2) */
    double dq[DRC_R];              /* rad: the applied correction at t_n */
    double dq_prev[DRC_R];         /* rad: at t_n-1 */
} DrcCorrection;

/* The filter's coefficients, derived once from the parameters. */
typedef struct {
    double hp_c, hp_d, b0, a1, a2;
    double step_max;               /* dq_rate_max h */
    double fade_step;              /* h / dq_fade (infinite for dq_fade = 0) */
    int fade_now;                  /* dq_fade = 0 */
} DrcCorrectionCoef;

void drc_correction_coef(DrcCorrectionCoef *c, double wp, double zp, double wh, double dq_rate_max,
                         double dq_fade, double h);
void drc_correction_reset(DrcCorrection *s);

/* One sample with the dynamic strains y[DRC_N] and the gate held over it. */
void drc_correction_sample(DrcCorrection *s, const DrcCorrectionCoef *c, const double gains[DRC_R][DRC_N],
                           double dq_max, const double *y, double gate);

/* Number of grid postures of the baked maps (0: no maps, the dynamic strain is the raw one). */
int drc_maps_points(void);

/* s_j(x) + sum_i a_ji(x) qdd_i + b_ji(x) qd_i^2 into out[DRC_N] (StrainMaps.quasi_static). */
void drc_maps_quasi_static(double x, const double *qdd, const double *qd, double *out);

/* Whether posture x [rad] is inside the maps' range (always for N <= 1); their range and source. */
int drc_maps_contain(double x);
double drc_maps_low(void);
double drc_maps_high(void);
const char *drc_maps_source(void);

#endif
