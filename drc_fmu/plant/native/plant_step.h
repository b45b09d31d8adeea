/* The flexible four-bar plant's time step in C: digital servo sample, generalized-alpha
 * quasi-Newton step with step halving, ERLS model evaluation element by element, outputs.
 *
 * The physics is modelled once, in Python (drc_fmu.mechanics.fourbar, drc_fmu.plant); Python
 * prepares the structure of one plant as plain arrays (DrcPlantModel) and this file does the
 * arithmetic of one communication step in one call. The Python model is the test oracle
 * (tests/test_plant_kernel.py: agreement to 1e-12 relative).
 *
 * C99, libc + libm only, no Python API; loaded with ctypes (drc_fmu.plant.kernel).
 * Compile with -ffp-contract=off so that products and sums round as numpy's do.
 * Matrices are row-major. Units SI: m, rad, s, N, N.m.
 */
#ifndef DRC_PLANT_STEP_H
#define DRC_PLANT_STEP_H

#include <stddef.h>
#include <stdint.h>

#define DRC_PLANT_ABI 5

/* Gauss points per element of the curvature stiffening (exact for its degree-6 integrands) */
#define DRC_PLANT_GAUSS 4

/* halvings of a step whose Newton iterations fail: h, h/2, ..., h/16 */
#define DRC_PLANT_LEVELS 5

/* per step length: the drive's exact [I, T] propagation (first-order hold in the speed error)
 * and the feed-forward filter decay, computed by Python (scipy expm) for h and its halvings */
enum {
    DRIVE_H, DRIVE_P00, DRIVE_P01, DRIVE_P10, DRIVE_P11, DRIVE_I_E0, DRIVE_T_E0, DRIVE_I_E1, DRIVE_T_E1,
    DRIVE_DECAY, DRIVE_KI_H, DRIVE_FF_DECAY, DRIVE_N
};

/* return codes of drc_plant_step; details in info[] */
enum {
    DRC_PLANT_OK = 0,
    DRC_PLANT_ASSEMBLY = 1,     /* the linkage does not assemble (info[1] = q) */
    DRC_PLANT_CONVERGENCE = 2,  /* Newton did not converge (info[1] = last correction [m], info[2] = h, info[3] = iterations) */
    DRC_PLANT_DIVERGED = 3,     /* the crank angle became infinite */
    DRC_PLANT_SINGULAR = 4,     /* singular iteration matrix */
    DRC_PLANT_BAD_CALL = 5      /* count < 1, h <= 0 or a table that does not match the model */
};

/* info[]: [0] code, [1..3] details, [4] steps, [5] Newton iterations, [6] matrix refreshes, [7] halvings */
#define DRC_PLANT_INFO 8

typedef struct {
    int32_t n_full;              /* N: full nodal vector (free DOFs first, then 5 constrained) */
    int32_t n_free;              /* e: elastic DOFs; the generalized coordinates are x = [u (e); q] */
    int32_t n_elements[3];       /* per link: crank, coupler, follower */
    int32_t gauge_links[3];      /* link of each gauge, in output order (crank, follower, coupler) */
    int32_t servo_on;            /* 0: no motor torque (free motion) */
    int32_t feedforward;         /* velocity feed-forward on */
    int32_t max_iter;            /* Newton iterations before a refresh */
    int32_t geometric;           /* 1: the links' geometric stiffness (FourBarParams.geometric_stiffness) */
    int32_t curvature;           /* 1: the links' curvature stiffening (FourBarParams.curvature_stiffening) */
    /* The element matrix of a link in global axes (6 x 6, the same for its elements) is
     * sum_j t_j(phi) C_j, t = (1, cos phi, sin phi, cos 2phi, sin 2phi). Per link, for mass (0)
     * and stiffness (1), the non-zero entries of the C_j on and above the diagonal (the C_j are
     * symmetric): entries term_start[j] .. term_start[j+1]-1 of term_entry (6 row + column) and
     * term_value belong to C_j. */
    int32_t term_start[3][2][6];
    const int32_t *nodes[3];     /* per link (n_elements + 1) x 3 global indices (x, y, theta) */
    const int32_t *term_entry[3][2];
    const double *term_value[3][2];
    const double *lumped;        /* N: diagonal of the lumped masses and inertias */
    const int32_t *sens_index;   /* N x 2: S_i = sum of sens_value[i][k] z[sens_index[i][k]] (the sparse */
    const double *sens_value;    /* N x 2   rows of drc_fmu.mechanics.fourbar_assembly's sensitivity map) */
    const double *gravity;       /* N: gravity times the downward translation field */
    const double *gauges;        /* 3 gauges x 3 rows (1, cos, sin) x e: strain = rows(phi) . u */
    double frame, crank, coupler, follower;   /* link lengths [m] */
    double eta, lam;             /* Rayleigh damping [1/s], [s] */
    double EA;                   /* axial stiffness [N] (geometric stiffness) */
    double element_length[3];    /* per link [m] (geometric stiffness) */
    /* curvature stiffening (drc_fmu.mechanics.curvature): the Gauss points as fractions of the element
     * length, and per link EI * weight * element length [N.m3] */
    double curv_xi[DRC_PLANT_GAUSS], curv_weight[3][DRC_PLANT_GAUSS];
    double alpha_m, alpha_f, gamma, beta;     /* generalized-alpha coefficients */
    double tol, refresh_ratio, extrapolate;   /* Newton: position tolerance [m], refresh ratio, predictor */
    double refresh_reach;        /* farthest iterate from the step start to refresh at [m or rad] */
    double Kpp, T_ff, torque_limit;           /* servo: position gain [1/s], feed-forward filter [s], limit [N.m] */
    double count;                /* encoder count [rad], 0 = ideal */
    double ripple_amplitude, ripple_periods;  /* [N.m], periods per revolution */
    double drive[DRC_PLANT_LEVELS][DRIVE_N];  /* drive coefficients for the current h and its halvings */
} DrcPlantModel;

/* State (doubles), n = e + 1:
 *   x (n), v (n), x'' (n), previous x'' (n), algorithmic acceleration a (n),
 *   servo: integral, torque, omega_ff, q_ref_prev, omega_ref (5),
 *   iteration-matrix step h (1; 0 = no matrix yet), iteration matrix (n x n). */
#define DRC_PLANT_SERVO_FIELDS 5
size_t drc_plant_state_size(int32_t n_free);
size_t drc_plant_work_size(int32_t n_full, int32_t n_free);
size_t drc_plant_iwork_size(int32_t n_full, int32_t n_free);
size_t drc_plant_model_size(void);
int32_t drc_plant_abi(void);

/* Forget cached factorizations (call after the state's iteration matrix was overwritten). */
void drc_plant_invalidate(double *work);

/* One communication step of `count` internal steps of length h [s]: the position reference goes
 * linearly from q_ref_start to q_ref_end across them (held when count == 1), the disturbance
 * torque [N.m] is held. out[7] = q (encoder), qd, strain crank, follower, coupler, motor torque,
 * follower angle. Returns a DRC_PLANT_* code; the state is then advanced up to the failure. On
 * success q_ref_start becomes q_ref_end (the caller sets only the new reference of the next step).
 * One struct argument: a ctypes call with one pointer costs a fraction of one with eleven. */
typedef struct {
    const DrcPlantModel *model;
    double *state, *work;
    int32_t *iwork;
    double *out, *info;
    double q_ref_start, q_ref_end, disturbance, h;
    int32_t count, pad;
} DrcPlantCall;

int32_t drc_plant_step(DrcPlantCall *call);

/* The outputs at the current state (after a reset or a restore), out[7] as drc_plant_step. */
int32_t drc_plant_outputs(const DrcPlantModel *model, const double *state, double *work, double *out,
                          double *info);

/* Test entry points: the Newton residual f + b load_q - M_gen acc at (x, v), and the quasi-Newton
 * iteration matrix M_gen + gamma' C_t + beta' K_t for step h at (x, v) (n x n). */
int32_t drc_plant_residual(const DrcPlantModel *model, double *work, const double *x, const double *v,
                           const double *acc, double load_q, double *res);
int32_t drc_plant_iteration_matrix(const DrcPlantModel *model, double *work, const double *x, const double *v,
                                   double h, double *matrix);

#endif
