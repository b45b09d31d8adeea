/* The controller (docs/drc.md): the maths, no FMI. Three parts, each switchable:
 *
 *   the plan      q_plan(l): the built-in law (optionally ZV/ZVD/EI-shaped) or the planner's history;
 *   the delay     dtau/dt = -I_cut tau - (beta^T A eps) / (beta^T C beta + psi),  A = A_dir diag(k),
 *                 l = t - tau, beta = dq_plan/dl (l)  (eps raw, or the dynamic strain);
 *   the correction dq = C(z) (dq_gain y), y the dynamic strain (drc_correction.h);
 *
 *   q_ref = q_plan(l) + dq,  qd_ref = beta dl/dt + d dq/dt,
 *
 * as a digital controller: explicit RK4 on the grid t_n = t0 + n * sample_period,
 * the inputs of a communication step held over its sample intervals. It is the
 * C twin of the Python reference implementation drc_fmu/control/drc.py (with
 * correction.py, strain_maps.py, plan_history.py, motion.py, shapers.py), written in
 * the same order of floating-point operations (compile with -ffp-contract=off), so
 * both agree bit for bit.
 *
 * r (DRC_R), n (DRC_N), the plan source (DRC_PLAN_INPUT) and the history size
 * (DRC_HISTORY) are fixed at build time by the generated drc_config.h, the strain
 * maps by the generated drc_maps.h.
 */
#ifndef DRC_LAW_H
#define DRC_LAW_H

#include <stddef.h>
#include <stdint.h>

#include "drc_config.h"
#include "drc_correction.h"

#define DRC_MAX_PULSES 3           /* impulses of the built-in plan's shaper (ZVD, EI: 3) */

/* The controller's parameters (FMU parameters, copied in at initialization). String
 * parameters are the index of their choice: drc_strain (raw, dynamic), profile
 * (DRC_PROFILE_NAMES), shaper (none, zv, zvd, ei), map_angle (reference, measured). */
typedef struct {
    double k[DRC_N];               /* per-gauge gains */
    double A_dir[DRC_R][DRC_N];    /* M_ER^T Omega G_dir */
    double C[DRC_R][DRC_R];        /* M_ER^T Omega M_ER */
    double I_cut;                  /* rad/s */
    double psi;
    int drc_enabled;
    int drc_strain;
    double q_start[DRC_R];         /* rad; planner mode: the position before the first plan sample */
    double q_end[DRC_R];           /* rad (built-in plan) */
    double t_start, t_motion;      /* s (built-in plan) */
    int profile;                   /* index into DRC_PROFILE_NAMES (built-in plan) */
    double accel_fraction;
    int shaper;                    /* built-in plan */
    double shaper_omega;           /* rad/s */
    double shaper_zeta, shaper_v_tol;
    int map_angle;
    int dq_enabled;
    double dq_gain[DRC_R][DRC_N];  /* rad per unit strain */
    double dq_wp, dq_zp, dq_wh;    /* rad/s, 1, rad/s */
    double dq_max, dq_rate_max;    /* rad, rad/s */
    double dq_fade;                /* s */
    double sample_period;          /* s */
} DrcParams;

/* The controller's inputs over one communication step (FMU inputs, held over the step). */
typedef struct {
    double strain[DRC_N];          /* gauge strains [1] */
#if DRC_PLAN_INPUT
    double q_plan[DRC_R];          /* rad: the planner's position at the step's start */
    double qd_plan[DRC_R];         /* rad/s: its velocity */
#endif
    double q_meas[DRC_R];          /* rad: measured angle (map_angle = measured) */
    double dq_gate;                /* [0, 1]: the correction's switch */
} DrcInputs;

/* One joint of the built-in plan: constants of its motion law. */
typedef struct {
    double q_start, q_end, dq, a, vmax, amax;   /* the law's shape constants */
    double scale, k_acc, k_cruise;              /* the velocity function's constants */
} DrcJoint;

typedef struct {
    DrcParams p;
    /* derived once */
    double A[DRC_R][DRC_N];        /* A_dir diag(k) */
    double decay;                  /* one RK4 step of dtau/dt = -I_cut tau */
    DrcJoint joint[DRC_R];
    int pulses;                    /* impulses of the plan's shaper (0: none) */
    double pulse_a[DRC_MAX_PULSES], pulse_t[DRC_MAX_PULSES];
    double t_end;                  /* end of the (shaped) built-in plan, in l */
    int needs_y;                   /* the law or the correction reads the dynamic strain */
    DrcCorrectionCoef coef;
    /* state */
    double t0;
    int64_t n;                     /* index of the latest sample instant */
    double tau;                    /* tau at t_n */
    int latched_valid;             /* the inputs held over [t_n, t_n+1] have been read */
    DrcInputs latched;
    double held[DRC_R];            /* w held over [t_n-1, t_n] */
    double held_y[DRC_N];          /* the dynamic strain used over [t_n-1, t_n] */
    DrcCorrection corr;
#if DRC_PLAN_INPUT
    /* plan history: the last DRC_HISTORY samples in a ring of DRC_HISTORY + 1 slots (the spare
     * slot keeps the sample a step dropped until the step has succeeded) */
    double ht[DRC_HISTORY + 1];
    double hq[DRC_HISTORY + 1][DRC_R];
    double hqd[DRC_HISTORY + 1][DRC_R];
    int h_first;                   /* ring index of the oldest sample */
    int h_count;
    int h_dropped;                 /* a sample has fallen out of the ring */
#endif
} DrcLaw;

/* The FMU's variables bind to the fields of DrcParams, DrcInputs and DrcOutputs of the same
 * name (FMU names: k_<gauge> -> k[j], A_dir[i,j] -> A_dir[i-1][j-1], q_start_<actuator> ->
 * q_start[i], strain_<gauge> -> strain[j], ...; drc_fmu/fmi/description.py generates the table),
 * so a declared parameter, input or output needs a field here and nothing else.
 *
 * Cross-parameter checks (each scalar's range is checked by the FMI core from the
 * generated table): C symmetric positive semi-definite; a built-in plan that moves; the
 * correction's corners below the Nyquist frequency; the plan's end points inside the strain
 * maps' posture range. Returns 0, or 1 with a message in msg. */
int drc_check(const DrcParams *p, char *msg, size_t len);

/* Derived constants and the state at t0 (tau = 0). */
void drc_init(DrcLaw *law, const DrcParams *p, double t0);

/* The outputs at the latest sample instant. */
typedef struct {
    double q_ref[DRC_R], qd_ref[DRC_R], beta[DRC_R];
    double tau, l;
    double dq[DRC_R];              /* rad */
    double strain_dyn[DRC_N];      /* [1] */
} DrcOutputs;

/* Advance from t by h [s] with the inputs of this step; the outputs at the end into *out.
 * Returns 0, or 1 with a message and the state unchanged. */
int drc_step(DrcLaw *law, double t, double h, const DrcInputs *in, DrcOutputs *out, char *msg, size_t len);

/* Outputs at the latest sample instant. Returns 0, or 1 with a message. */
int drc_outputs(const DrcLaw *law, DrcOutputs *out, char *msg, size_t len);

#endif
