/* The flexible four-bar plant's time step (see plant_step.h).
 *
 * Each routine names the Python function it mirrors (drc_fmu/mechanics/kinematics.py link_trig,
 * fourbar_assembly.py configuration, fourbar.py FourBar.evaluate / tangent / strains,
 * plant/integrators.py GeneralizedAlpha.step, plant/servo.py Servo, plant/model.py Plant.step);
 * scalar expressions keep Python's operation order so that they round the same. What differs is
 * how the matrices are used: Python assembles M(q), K(q) from dense trigonometric stacks; here
 * the per-link element matrices (6 x 6, the same for every element of a uniform link) are formed
 * from their trigonometric coefficients and applied element by element, so an iteration costs
 * O(elements) instead of O(N^2), and the dense matrices are assembled only when the quasi-Newton
 * iteration matrix is refreshed. The iteration matrix is factorized (LU, partial pivoting) where
 * Python inverts it; both are exact up to rounding. Over 400 lines because the model evaluation,
 * its tangent and the integrator share the element-wise helpers and one workspace layout.
 */
#include "plant_step.h"

#include <math.h>
#include <string.h>

enum { NCOEF = 5, E36 = 36 };

/* the residual's element loops, specialized per term by inlining (GCC and Clang; a hint elsewhere): without
 * it the compiler keeps geometric_element out of line and the flags as run-time tests, ~2 % more
 * instructions per step */
#if defined(__GNUC__)
#define HOT_INLINE inline __attribute__((always_inline))
#else
#define HOT_INLINE inline
#endif

/* ---------------------------------------------------------------- sizes and workspace layout */

size_t drc_plant_state_size(int32_t e) { size_t n = (size_t)e + 1; return 5 * n + DRC_PLANT_SERVO_FIELDS + 1 + n * n; }
size_t drc_plant_model_size(void) { return sizeof(DrcPlantModel); }
int32_t drc_plant_abi(void) { return DRC_PLANT_ABI; }

/* work (doubles): [0..3] LU slot keys (valid0, slope0, valid1, slope1), [4] slot to replace next,
 * then the vectors and matrices below */
enum { W_META = 8 };

/* the inverse iteration matrix is stored in blocks of INV_B rows, column by column within a block
 * ([block][column][row in block], rows beyond n zero), so that applying it keeps a block of the
 * result in registers (inv_apply) */
enum { INV_B = 8 };
static size_t inv_size(int32_t n) { return (size_t)((n + INV_B - 1) / INV_B) * INV_B * (size_t)n; }

typedef struct {
    double *base;       /* the work array (its first W_META entries: the factorization cache keys) */
    double fail_q;      /* crank angle of the last kinematics failure [rad] */
    double *x, *v, *acc, *corr, *sol, *xk, *vk, *ak, *pred, *xs, *vs;   /* n */
    double *scratch;    /* n x n: lu_inverse's row operations */
    double *S, *Sp, *ud, *vv, *av, *bv, *uu, *p0, *p1, *p2, *p3, *p4;  /* N (ud, uu: u', u zero-padded) */
    double *links;      /* 3 links x 6 (M0 M1 M2 K0 K1 K2) x 36 */
    double *mee, *mpee, *kee;   /* e x e (refresh) */
    double *gee, *gc, *gq;   /* geometric stiffness and damping (refresh): e x e, e x e, N */
    double *t0, *t1, *t2, *t3, *t4, *t5, *t6, *t7;  /* N (refresh) */
    double *lu;         /* n x n: the factorization's scratch */
    double *inv[2];     /* the two cached inverses, in row blocks of INV_B (inv_apply) */
} Work;

static size_t layout(int32_t N, int32_t e, double *base, Work *wk) {
    size_t n = (size_t)e + 1, off = W_META;
    double *b = base;
#define TAKE(ptr, count) do { if (b) (ptr) = b + off; off += (count); } while (0)
    Work dummy;
    if (!b) wk = &dummy;
    wk->base = b;
    wk->fail_q = 0.0;
    TAKE(wk->x, n); TAKE(wk->v, n); TAKE(wk->acc, n); TAKE(wk->corr, n); TAKE(wk->sol, n); TAKE(wk->xk, n);
    TAKE(wk->vk, n); TAKE(wk->ak, n); TAKE(wk->pred, n); TAKE(wk->xs, n); TAKE(wk->vs, n);
    TAKE(wk->S, N); TAKE(wk->Sp, N); TAKE(wk->ud, N); TAKE(wk->vv, N); TAKE(wk->av, N);
    TAKE(wk->bv, N); TAKE(wk->uu, N); TAKE(wk->p0, N); TAKE(wk->p1, N); TAKE(wk->p2, N); TAKE(wk->p3, N);
    TAKE(wk->p4, N);
    TAKE(wk->links, 3 * 6 * E36);
    TAKE(wk->mee, (size_t)e * e); TAKE(wk->mpee, (size_t)e * e); TAKE(wk->kee, (size_t)e * e);
    TAKE(wk->gee, (size_t)e * e); TAKE(wk->gc, (size_t)e * e); TAKE(wk->gq, N);
    TAKE(wk->t0, N); TAKE(wk->t1, N); TAKE(wk->t2, N); TAKE(wk->t3, N); TAKE(wk->t4, N);
    TAKE(wk->t5, N); TAKE(wk->t6, N); TAKE(wk->t7, N);
    TAKE(wk->lu, n * n); TAKE(wk->scratch, n * n);
    TAKE(wk->inv[0], inv_size(n)); TAKE(wk->inv[1], inv_size(n));
#undef TAKE
    return off;
}

size_t drc_plant_work_size(int32_t N, int32_t e) { return layout(N, e, NULL, NULL); }
size_t drc_plant_iwork_size(int32_t N, int32_t e) { (void)N; return 2 * ((size_t)e + 1); }
void drc_plant_invalidate(double *work) { work[0] = work[2] = 0.0; work[4] = 0.0; }

/* ------------------------------------------------------------------------------ kinematics */

typedef struct { double c[3], s[3], w[3], a[3]; } Trig;

/* link_trig: cos/sin of the link angles and dphi/dq, d2phi/dq2 of coupler and follower */
static int32_t link_trig(const DrcPlantModel *m, double q, Trig *t) {
    if (isinf(q)) return DRC_PLANT_DIVERGED;
    double frame = m->frame, crank = m->crank, coupler = m->coupler, follower = m->follower;
    double c1 = cos(q), s1 = sin(q);
    double bx = crank * c1, by = crank * s1;
    double dx = -frame - bx, dy = -by;
    double dist2 = dx * dx + dy * dy;
    double dist = sqrt(dist2);
    if (dist == 0.0) return DRC_PLANT_ASSEMBLY;
    double along = (dist2 + coupler * coupler - follower * follower) / (2.0 * dist);
    double h2 = coupler * coupler - along * along;
    if (h2 <= 0.0) return DRC_PLANT_ASSEMBLY;
    double hh = sqrt(h2);
    double ux = dx / dist, uy = dy / dist;
    double cx = bx + along * ux - hh * uy;
    double cy = by + along * uy + hh * ux;
    double c2 = (cx - bx) / coupler, s2 = (cy - by) / coupler;
    double c3 = (cx + frame) / follower, s3 = cy / follower;
    double sin32 = s3 * c2 - c3 * s2;
    if (fabs(sin32) < 1e-9) return DRC_PLANT_ASSEMBLY;
    double sin31 = s3 * c1 - c3 * s1, sin21 = s2 * c1 - c2 * s1;
    double cos13 = c1 * c3 + s1 * s3, cos12 = c1 * c2 + s1 * s2, cos23 = c2 * c3 + s2 * s3;
    double w2 = -crank * sin31 / (coupler * sin32);
    double w3 = -crank * sin21 / (follower * sin32);
    double a2 = (crank * cos13 + coupler * w2 * w2 * cos23 - follower * w3 * w3) / (coupler * sin32);
    double a3 = (crank * cos12 + coupler * w2 * w2 - follower * w3 * w3 * cos23) / (follower * sin32);
    t->c[0] = c1; t->s[0] = s1; t->w[0] = 1.0; t->a[0] = 0.0;
    t->c[1] = c2; t->s[1] = s2; t->w[1] = w2; t->a[1] = a2;
    t->c[2] = c3; t->s[2] = s3; t->w[2] = w3; t->a[2] = a3;
    return DRC_PLANT_OK;
}

/* configuration: per link the trig rows of orders 0..2 (r[l][order][1..4]) and S, S' = G z */
static void configuration(const DrcPlantModel *m, const Trig *t, int order, double r[3][3][NCOEF],
                          double *S, double *Sp) {
    double z[9][2];
    for (int l = 0; l < 3; ++l) {
        double cl = t->c[l], sl = t->s[l], wl = t->w[l], al = t->a[l];
        double cc = cl * cl - sl * sl, ss = 2.0 * cl * sl;
        double dc = -sl * wl, ds = cl * wl, ww = wl * wl;
        double ddc = -al * sl - ww * cl, dds = al * cl - ww * sl;
        double *r0 = r[l][0], *r1 = r[l][1], *r2 = r[l][2];
        r0[0] = 1.0; r0[1] = cl; r0[2] = sl; r0[3] = cc; r0[4] = ss;
        r1[0] = 0.0; r1[1] = dc; r1[2] = ds; r1[3] = -2.0 * ss * wl; r1[4] = 2.0 * cc * wl;
        if (order > 2) {
            r2[0] = 0.0; r2[1] = ddc; r2[2] = dds;
            r2[3] = -4.0 * cc * ww - 2.0 * ss * al; r2[4] = -4.0 * ss * ww + 2.0 * cc * al;
        }
        z[3 * l][0] = dc; z[3 * l][1] = ddc; z[3 * l + 1][0] = ds; z[3 * l + 1][1] = dds;
        z[3 * l + 2][0] = wl; z[3 * l + 2][1] = al;
    }
    const int32_t *gi = m->sens_index;
    const double *gv = m->sens_value;
    for (int32_t i = 0; i < m->n_full; ++i) {
        int32_t a = gi[2 * i], b = gi[2 * i + 1];
        S[i] = gv[2 * i] * z[a][0] + gv[2 * i + 1] * z[b][0];
        Sp[i] = gv[2 * i] * z[a][1] + gv[2 * i + 1] * z[b][1];
    }
}

/* out[6 j + i] = out[6 i + j] for i < j: the lower triangle of symmetric 6 x 6 matrices */
static void mirror6(double *out, int count) {
    for (int c = 0; c < count; ++c, out += E36)
        for (int i = 1; i < 6; ++i)
            for (int j = 0; j < i; ++j) out[6 * i + j] = out[6 * j + i];
}

/* per link: the element matrices (global axes) and their q-derivatives of orders 0..orders-1:
 * links[(6 l + k) * 36]: k = 0, 1, 2 mass, 3, 4, 5 stiffness. The terms are those on and above the
 * diagonal (the matrices are symmetric); the lower triangle is mirrored. */
static void element_matrices(const DrcPlantModel *m, double r[3][3][NCOEF], int orders, double *links) {
    for (int l = 0; l < 3; ++l) {
        for (int kind = 0; kind < 2; ++kind) {
            double *out = links + (6 * l + 3 * kind) * E36;
            memset(out, 0, (size_t)orders * E36 * sizeof(double));
            const int32_t *start = m->term_start[l][kind], *entry = m->term_entry[l][kind];
            const double *value = m->term_value[l][kind];
            for (int32_t t = start[0]; t < start[1]; ++t) out[entry[t]] = value[t];   /* C_0: constant */
            for (int j = 1; j < NCOEF; ++j) {
                double t0 = r[l][0][j], t1 = r[l][1][j], t2 = r[l][2][j];
                if (orders == 2)
                    for (int32_t t = start[j]; t < start[j + 1]; ++t) {
                        int32_t k = entry[t];
                        double c = value[t];
                        out[k] += t0 * c;
                        out[E36 + k] += t1 * c;
                    }
                else
                    for (int32_t t = start[j]; t < start[j + 1]; ++t) {
                        int32_t k = entry[t];
                        double c = value[t];
                        out[k] += t0 * c;
                        out[E36 + k] += t1 * c;
                        out[2 * E36 + k] += t2 * c;
                    }
            }
            mirror6(out, orders);
        }
    }
}

/* out += A_e in over every element of every link, for `count` (matrix kind, in, out) triples */
typedef struct { int which; const double *in; double *out; } Product;

static void apply(const DrcPlantModel *m, const double *links, const Product *p, int count) {
    for (int l = 0; l < 3; ++l) {
        const int32_t *nodes = m->nodes[l];
        for (int32_t k = 0; k < m->n_elements[l]; ++k) {
            const int32_t *idx = nodes + 3 * k;   /* node k then node k + 1: six consecutive indices */
            for (int c = 0; c < count; ++c) {
                const double *A = links + (6 * l + p[c].which) * E36;
                double g[6];
                for (int j = 0; j < 6; ++j) g[j] = p[c].in[idx[j]];
                for (int i = 0; i < 6; ++i) {
                    const double *row = A + 6 * i;
                    double sum = 0.0;
                    for (int j = 0; j < 6; ++j) sum += row[j] * g[j];
                    p[c].out[idx[i]] += sum;
                }
            }
        }
    }
}

/* out += A g for a symmetric 6 x 6 element matrix, read by columns (= rows): each out[i] sums
 * A[i][j] g[j] in the order j = 0..5 as a dot product would, and the i-loop vectorizes */
static inline void matvec6(const double *A, const double *g, double *out) {
    double s[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int j = 0; j < 6; ++j) {
        const double *column = A + 6 * j, gj = g[j];
        for (int i = 0; i < 6; ++i) s[i] += column[i] * gj;
    }
    for (int i = 0; i < 6; ++i) out[i] = s[i];
}

/* The residual's products in one pass over the elements: p0 += M av, p1 += M' vv, p2 += M' g,
 * p3 += K bv, p4 += K' uu (each element's inputs gathered once) */
static void residual_products(const DrcPlantModel *m, const double *links, const double *av, const double *vv,
                              const double *g, const double *bv, const double *uu, double *p0, double *p1,
                              double *p2, double *p3, double *p4) {
    for (int l = 0; l < 3; ++l) {
        const int32_t *nodes = m->nodes[l];
        const double *M0 = links + 6 * l * E36, *M1 = M0 + E36, *K0 = M0 + 3 * E36, *K1 = M0 + 4 * E36;
        for (int32_t k = 0; k < m->n_elements[l]; ++k) {
            const int32_t *idx = nodes + 3 * k;
            double in[5][6], out[5][6];
            for (int j = 0; j < 6; ++j) {
                int32_t d = idx[j];
                in[0][j] = av[d]; in[1][j] = vv[d]; in[2][j] = g[d]; in[3][j] = bv[d]; in[4][j] = uu[d];
            }
            matvec6(M0, in[0], out[0]);
            matvec6(M1, in[1], out[1]);
            matvec6(M1, in[2], out[2]);
            matvec6(K0, in[3], out[3]);
            matvec6(K1, in[4], out[4]);
            for (int i = 0; i < 6; ++i) {
                int32_t d = idx[i];
                p0[d] += out[0][i]; p1[d] += out[1][i]; p2[d] += out[2][i]; p3[d] += out[3][i]; p4[d] += out[4][i];
            }
        }
    }
}

/* out (e x e) += the free-free block of the assembled matrix `which` */
static void assemble_ee(const DrcPlantModel *m, const double *links, int which, double *out) {
    int32_t e = m->n_free;
    for (int l = 0; l < 3; ++l) {
        const int32_t *nodes = m->nodes[l];
        for (int32_t k = 0; k < m->n_elements[l]; ++k) {
            const int32_t *idx = nodes + 3 * k;
            const double *A = links + (6 * l + which) * E36;
            for (int i = 0; i < 6; ++i) {
                if (idx[i] >= e) continue;
                for (int j = 0; j < 6; ++j)
                    if (idx[j] < e) out[(size_t)idx[i] * e + idx[j]] += A[6 * i + j];
            }
        }
    }
}

/* ------------------------------------------------------------------ geometric stiffness */

/* local = Lambda(phi) global for one element's six DOFs */
static inline void to_local(double c, double s, const double *b, double *d) {
    for (int o = 0; o < 6; o += 3) {
        d[o] = c * b[o] + s * b[o + 1];
        d[o + 1] = c * b[o + 1] - s * b[o];
        d[o + 2] = b[o + 2];
    }
}

/* fem.bending_geometric_local: the Hermite geometric matrix of an element of length L [1/m, 1, m] */
static void geometric_matrix(double L, double G[4][4]) {
    double inv = 1.0 / (30.0 * L), LL = L * L;
    double g[4][4] = {{36.0, 3.0 * L, -36.0, 3.0 * L}, {3.0 * L, 4.0 * LL, -3.0 * L, -LL},
                      {-36.0, -3.0 * L, 36.0, -3.0 * L}, {3.0 * L, -LL, -3.0 * L, 4.0 * LL}};
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) G[i][j] = g[i][j] * inv;
}

/* out = Lambda^T H Lambda (6 x 6, row-major): H Lambda by columns, then Lambda^T by rows */
static void rotate6(double H[6][6], double c, double s, double *out) {
    double HL[6][6];
    for (int i = 0; i < 6; ++i)
        for (int o = 0; o < 6; o += 3) {
            HL[i][o] = H[i][o] * c - H[i][o + 1] * s;
            HL[i][o + 1] = H[i][o] * s + H[i][o + 1] * c;
            HL[i][o + 2] = H[i][o + 2];
        }
    for (int j = 0; j < 6; ++j)
        for (int o = 0; o < 6; o += 3) {
            out[6 * o + j] = c * HL[o][j] - s * HL[o + 1][j];
            out[6 * (o + 1) + j] = s * HL[o][j] + c * HL[o + 1][j];
            out[6 * (o + 2) + j] = HL[o + 2][j];
        }
}

/* GeometricStiffness (drc_fmu/mechanics/geometric.py) for one element of a link at angle (c, s), G its
 * geometric matrix, d (6) its local displacements Lambda b (b the global nodal displacements) and bd
 * (6) its global nodal velocities: adds dV/db + lam D bd
 * (global; the damping of the second-order axial strain rate when lam != 0) to force and dV/dphi to
 * *dphi; with hess, also d2V/db2 + lam dD/db bd into hess, lam D into cmat (6 x 6 each), d2V/db dphi
 * (6) into mixed and d2V/dphi2 into *hpp. Local DOFs d = (a1, w1, th1, a2, w2, th2) = Lambda b,
 * W = (w1, th1, w2, th2). One pass: the local displacements and G W serve every term. */
static HOT_INLINE void geometric_element(const double G[4][4], double c, double s, double ea_l, double lam, const double *d,
                              const double *bd, double *force, double *dphi, double *hess, double *cmat,
                              double *mixed, double *hpp) {
    static const int wp[4] = {1, 2, 4, 5};
    double W[4] = {d[1], d[2], d[4], d[5]}, GW[4], wgw = 0.0;
    for (int i = 0; i < 4; ++i) {
        double sum = 0.0;
        for (int j = 0; j < 4; ++j) sum += G[i][j] * W[j];
        GW[i] = sum;
        wgw += W[i] * sum;
    }
    double N = ea_l * (d[3] - d[0] + 0.5 * wgw);   /* axial force from the element's mean strain [N] */
    double g[6], t[6];
    g[3] = 0.5 * ea_l * wgw;
    g[0] = -g[3];
    for (int i = 0; i < 4; ++i) g[wp[i]] = N * GW[i];
    *dphi += g[0] * d[1] - g[1] * d[0] + g[3] * d[4] - g[4] * d[3];
    memcpy(t, g, sizeof t);
    double Wd[4] = {0.0, 0.0, 0.0, 0.0}, rate = 0.0;
    if (lam != 0.0) {
        double dd[6];
        to_local(c, s, bd, dd);
        double sdot = 0.0;
        Wd[0] = dd[1]; Wd[1] = dd[2]; Wd[2] = dd[4]; Wd[3] = dd[5];
        for (int i = 0; i < 4; ++i) sdot += GW[i] * Wd[i];
        rate = ea_l * (dd[3] - dd[0] + sdot);
        t[3] += lam * (ea_l * sdot);
        t[0] -= lam * (ea_l * sdot);
        for (int i = 0; i < 4; ++i) t[wp[i]] += lam * (rate * GW[i]);
    }
    for (int o = 0; o < 6; o += 3) {
        force[o] += c * t[o] - s * t[o + 1];
        force[o + 1] += s * t[o] + c * t[o + 1];
        force[o + 2] += t[o + 2];
    }
    if (!hess) return;
    double H[6][6] = {{0.0}};
    for (int i = 0; i < 4; ++i) {
        double cross = ea_l * GW[i];
        for (int j = 0; j < 4; ++j) H[wp[i]][wp[j]] = N * G[i][j] + cross * GW[j];
        H[3][wp[i]] = H[wp[i]][3] = cross;
        H[0][wp[i]] = H[wp[i]][0] = -cross;
    }
    /* J d per node (w, -a, 0); J^T g per node (-g_w, g_a, 0) */
    double jd[6] = {d[1], -d[0], 0.0, d[4], -d[3], 0.0}, loc[6], hjd[6];
    double pp = 0.0;
    for (int i = 0; i < 6; ++i) {
        double sum = 0.0;
        for (int j = 0; j < 6; ++j) sum += H[i][j] * jd[j];
        hjd[i] = sum;
        pp += jd[i] * sum;
    }
    pp -= g[0] * d[0] + g[1] * d[1] + g[3] * d[3] + g[4] * d[4];   /* g . J J d */
    *hpp += pp;
    loc[0] = -g[1] + hjd[0]; loc[1] = g[0] + hjd[1]; loc[2] = hjd[2];
    loc[3] = -g[4] + hjd[3]; loc[4] = g[3] + hjd[4]; loc[5] = hjd[5];
    for (int o = 0; o < 6; o += 3) {
        mixed[o] = c * loc[o] - s * loc[o + 1];
        mixed[o + 1] = s * loc[o] + c * loc[o + 1];
        mixed[o + 2] = loc[o + 2];
    }
    if (lam == 0.0) {
        rotate6(H, c, s, hess);
        memset(cmat, 0, 36 * sizeof(double));
        return;
    }
    double D[6][6] = {{0.0}}, GWd[4];
    for (int i = 0; i < 4; ++i) {   /* G W' (the tangent only) */
        double sum = 0.0;
        for (int j = 0; j < 4; ++j) sum += G[i][j] * Wd[j];
        GWd[i] = sum;
    }
    for (int i = 0; i < 4; ++i) {
        double cross = ea_l * GW[i], crossd = ea_l * GWd[i];
        for (int j = 0; j < 4; ++j) {
            D[wp[i]][wp[j]] = lam * (cross * GW[j]);
            H[wp[i]][wp[j]] += lam * (rate * G[i][j] + cross * GWd[j]);
        }
        D[3][wp[i]] = D[wp[i]][3] = lam * cross;
        D[0][wp[i]] = D[wp[i]][0] = -(lam * cross);
        H[3][wp[i]] += lam * crossd;
        H[0][wp[i]] -= lam * crossd;
    }
    rotate6(H, c, s, hess);
    rotate6(D, c, s, cmat);
}

/* ---------------------------------------------------------------- curvature stiffening */

enum { GP = DRC_PLANT_GAUSS };

/* dV_C/dW of one element, W = (w1, th1, w2, th2) = (d[1], d[2], d[4], d[5]) its local transverse DOFs
 * (dV_C/dw2 = -dV_C/dw1: returns g_w1, g_th1, g_th2), V_C = 1/2 sum_p weight_p w''_p^2 w'_p^2 at the
 * Gauss points xi_p. The residual's part of the term, so it goes through the polynomial coefficients of
 * w' (~100 flops per element instead of the ~150 of the shape-function rows): w' = p0 + p1 x + p2 x^2
 * with p0 = th1, p1 = 6 D - 4 th1 - 2 th2, p2 = -6 D + 3 th1 + 3 th2, D = (w2 - w1) / L, and
 * L w'' = p1 + 2 p2 x; `scaled` = weight / L^2, so that V_C = 1/2 sum_p scaled_p w'_p^2 (L w''_p)^2. */
static HOT_INLINE void curvature_gradient(const double *xi, const double *scaled, double inv, const double *d,
                                      double g[3]) {
    double D = (d[4] - d[1]) * inv;
    double p0 = d[2], p1 = 6.0 * D - 4.0 * d[2] - 2.0 * d[5], p2 = -6.0 * D + 3.0 * d[2] + 3.0 * d[5];
    double g0 = 0.0, g1 = 0.0, g2 = 0.0;
    for (int p = 0; p < GP; ++p) {
        double x = xi[p];
        double w1 = p0 + x * (p1 + x * p2), w2 = p1 + 2.0 * x * p2;   /* w', L w'' */
        double f = scaled[p] * (w1 * w2);
        double a = f * w1, b = f * w2;    /* dV_C/d(L w''), dV_C/dw' */
        double bx = b * x;
        g0 += b;
        g1 += bx + a;
        g2 += (bx + 2.0 * a) * x;
    }
    g[0] = -6.0 * inv * (g1 - g2);        /* dV_C/dw1 (dV_C/dw2 = -it) */
    g[1] = g0 - 4.0 * g1 + 3.0 * g2;      /* dV_C/dth1 */
    g[2] = -2.0 * g1 + 3.0 * g2;          /* dV_C/dth2 */
}

/* adds Lambda^T g (global) of g = dV_C/dd = (0, g_w1, g_th1, 0, -g_w1, g_th2) to force, g . J d to *dphi */
static inline void curvature_force(const double g[3], double c, double s, const double *d, double *force,
                                   double *dphi) {
    force[0] -= s * g[0]; force[1] += c * g[0]; force[2] += g[1];
    force[3] += s * g[0]; force[4] -= c * g[0]; force[5] += g[2];
    *dphi -= g[0] * (d[0] - d[3]);
}

/* curvature.hermite_derivatives: rows of w' [1] and w'' [1/m] of (w1, th1, w2, th2) at x = xi L */
static void hermite_rows(double L, double xi, double d1[4], double d2[4]) {
    double x = xi, xx = x * x;
    d1[0] = (-6.0 * x + 6.0 * xx) / L; d1[1] = 1.0 - 4.0 * x + 3.0 * xx;
    d1[2] = (6.0 * x - 6.0 * xx) / L; d1[3] = -2.0 * x + 3.0 * xx;
    d2[0] = (-6.0 + 12.0 * x) / (L * L); d2[1] = (-4.0 + 6.0 * x) / L;
    d2[2] = (6.0 - 12.0 * x) / (L * L); d2[3] = (-2.0 + 6.0 * x) / L;
}

/* CurvatureStiffening (drc_fmu/mechanics/curvature.py) for one element of a link at angle (c, s), length L,
 * d (6) its local displacements, for the tangent: adds dV_C/db (global) to force, dV_C/dphi to *dphi,
 * d2V_C/dphi2 to *hpp, and d2V_C/db2 (6 x 6) and d2V_C/db dphi (6) into hess and mixed (added to what
 * is there when `add`, else written). */
static void curvature_element(const double *xi, const double *weight, double L, double c, double s, const double *d,
                              double *force, double *dphi, double *hess, double *mixed, double *hpp, int add) {
    double inv = 1.0 / L, scaled[GP], g[3];
    for (int p = 0; p < GP; ++p) scaled[p] = weight[p] * inv * inv;
    curvature_gradient(xi, scaled, inv, d, g);
    curvature_force(g, c, s, d, force, dphi);
    double gW[4] = {g[0], g[1], -g[0], g[2]}, W[4] = {d[1], d[2], d[4], d[5]}, w1[GP], w2[GP];
    static const int wp[4] = {1, 2, 4, 5};
    double H[6][6] = {{0.0}};
    for (int p = 0; p < GP; ++p) {
        double r1[4], r2[4];
        hermite_rows(L, xi[p], r1, r2);
        w1[p] = r1[0] * W[0] + r1[1] * W[1] + r1[2] * W[2] + r1[3] * W[3];
        w2[p] = r2[0] * W[0] + r2[1] * W[1] + r2[2] * W[2] + r2[3] * W[3];
        double a = weight[p] * w1[p] * w1[p], bb = weight[p] * w2[p] * w2[p], x = 2.0 * weight[p] * w1[p] * w2[p];
        for (int i = 0; i < 4; ++i)
            for (int j = 0; j < 4; ++j)
                H[wp[i]][wp[j]] += a * r2[i] * r2[j] + bb * r1[i] * r1[j] + x * (r2[i] * r1[j] + r1[i] * r2[j]);
    }
    /* the phi terms as geometric_element's, with g_a = 0: J d = (w, -a, 0), J^T g = (-g_w, 0, 0) per node */
    double jd[6] = {d[1], -d[0], 0.0, d[4], -d[3], 0.0}, hjd[6], pp = 0.0;
    for (int i = 0; i < 6; ++i) {
        double sum = 0.0;
        for (int j = 0; j < 6; ++j) sum += H[i][j] * jd[j];
        hjd[i] = sum;
        pp += jd[i] * sum;
    }
    pp -= gW[0] * (d[1] - d[4]);   /* g . J J d */
    *hpp += pp;
    double loc[6] = {-gW[0] + hjd[0], hjd[1], hjd[2], -gW[2] + hjd[3], hjd[4], hjd[5]};
    double rot[6], global[36];
    for (int o = 0; o < 6; o += 3) {
        rot[o] = c * loc[o] - s * loc[o + 1];
        rot[o + 1] = s * loc[o] + c * loc[o + 1];
        rot[o + 2] = loc[o + 2];
    }
    rotate6(H, c, s, global);
    for (int i = 0; i < 6; ++i) mixed[i] = add ? mixed[i] + rot[i] : rot[i];
    for (int i = 0; i < 36; ++i) hess[i] = add ? hess[i] + global[i] : global[i];
}

/* The geometric stiffness and the curvature stiffening over every element for the tangent (refresh), in
 * one pass (the element's local displacements serve both): gee += d2V/du2 + lam dD/du u', gc += lam D,
 * gq += d2V/du dq, *kqq = d2V/dq2 (FourBar.tangent), V = V_G + V_C, each term present per its flag. */
static void elastic_terms(const DrcPlantModel *m, const Trig *t, const double *uu, const double *ud, double *gee,
                          double *gc, double *gq, double *kqq) {
    int32_t e = m->n_free;
    int geometric = m->geometric, curvature = m->curvature;
    double qq = 0.0, lam = m->lam;
    for (int l = 0; l < 3; ++l) {
        const int32_t *nodes = m->nodes[l];
        double L = m->element_length[l], ea_l = m->EA / L, c = t->c[l], s = t->s[l];
        double dphi = 0.0, hpp = 0.0, wl = t->w[l], G[4][4];
        if (geometric) geometric_matrix(L, G);
        for (int32_t k = 0; k < m->n_elements[l]; ++k) {
            const int32_t *idx = nodes + 3 * k;
            double b[6], bd[6], d[6], force[6] = {0.0}, hess[36], mixed[6], cmat[36];
            for (int j = 0; j < 6; ++j) { b[j] = uu[idx[j]]; bd[j] = ud[idx[j]]; }
            to_local(c, s, b, d);
            if (geometric) geometric_element(G, c, s, ea_l, lam, d, bd, force, &dphi, hess, cmat, mixed, &hpp);
            if (curvature)
                curvature_element(m->curv_xi, m->curv_weight[l], L, c, s, d, force, &dphi, hess, mixed, &hpp,
                                  geometric);
            for (int i = 0; i < 6; ++i) {
                int32_t r = idx[i];
                if (r >= e) continue;
                gq[r] += wl * mixed[i];
                for (int j = 0; j < 6; ++j) {
                    int32_t col = idx[j];
                    if (col >= e) continue;
                    gee[(size_t)r * e + col] += hess[6 * i + j];
                    if (geometric) gc[(size_t)r * e + col] += cmat[6 * i + j];
                }
            }
        }
        qq += hpp * (wl * wl) + dphi * t->a[l];
    }
    *kqq = qq;
}

/* The residual's part of elastic_terms: res[free] -= dV/du + lam D(u) u' (u, u' zero-padded to N), returns
 * dV/dq (FourBar.evaluate); for constant flags, so that the compiler specializes each call of
 * elastic_forces (the residual's hot loop) for its terms */
static HOT_INLINE double force_pass(const DrcPlantModel *m, const Trig *t, const double *uu, const double *ud, double *res,
                                int geometric, int curvature) {
    int32_t e = m->n_free;
    double dq = 0.0, lam = m->lam;
    for (int l = 0; l < 3; ++l) {
        const int32_t *nodes = m->nodes[l];
        double L = m->element_length[l], ea_l = m->EA / L, c = t->c[l], s = t->s[l];
        double dphi = 0.0, hpp = 0.0, G[4][4], inv = 1.0 / L, scaled[GP];
        if (geometric) geometric_matrix(L, G);
        if (curvature)
            for (int p = 0; p < GP; ++p) scaled[p] = m->curv_weight[l][p] * inv * inv;
        for (int32_t k = 0; k < m->n_elements[l]; ++k) {
            const int32_t *idx = nodes + 3 * k;
            double b[6], bd[6], d[6], force[6] = {0.0};
            for (int j = 0; j < 6; ++j) { b[j] = uu[idx[j]]; bd[j] = ud[idx[j]]; }
            to_local(c, s, b, d);
            if (geometric) geometric_element(G, c, s, ea_l, lam, d, bd, force, &dphi, NULL, NULL, NULL, &hpp);
            if (curvature) {
                double g[3];
                curvature_gradient(m->curv_xi, scaled, inv, d, g);
                curvature_force(g, c, s, d, force, &dphi);
            }
            for (int i = 0; i < 6; ++i) {
                int32_t r = idx[i];
                if (r < e) res[r] -= force[i];
            }
        }
        dq += dphi * t->w[l];
    }
    return dq;
}

static double elastic_forces(const DrcPlantModel *m, const Trig *t, const double *uu, const double *ud, double *res) {
    if (m->geometric && m->curvature) return force_pass(m, t, uu, ud, res, 1, 1);
    if (m->geometric) return force_pass(m, t, uu, ud, res, 1, 0);
    return force_pass(m, t, uu, ud, res, 0, 1);
}

/* --------------------------------------------------------------------------- the model */

/* FourBar.evaluate with the Newton residual: res = f + load - M_gen acc at x, v (n each) */
static int32_t residual(const DrcPlantModel *m, Work *wk, const double *x, const double *v, const double *acc,
                        double load_q, double *res) {
    int32_t N = m->n_full, e = m->n_free;
    Trig t;
    int32_t code = link_trig(m, x[e], &t);
    if (code) { wk->fail_q = x[e]; return code; }
    double r[3][3][NCOEF];
    configuration(m, &t, 2, r, wk->S, wk->Sp);
    element_matrices(m, r, 2, wk->links);
    double qd = v[e], acc_q = acc[e];
    const double *S = wk->S, *Sp = wk->Sp, *g = m->gravity;
    for (int32_t i = 0; i < N; ++i) {
        int free_ = i < e;
        double ud = free_ ? v[i] : 0.0, u = free_ ? x[i] : 0.0;
        double w = (free_ ? acc[i] : 0.0) + S[i] * acc_q;          /* acceleration of the nodes */
        double y1 = (qd * qd) * Sp[i] + (free_ ? m->eta * ud : 0.0);
        wk->vv[i] = S[i] * qd + ud;                                 /* nodal velocity */
        wk->av[i] = g[i] - y1 - w;
        wk->bv[i] = u + m->lam * ud;
        wk->uu[i] = u;
        wk->ud[i] = ud;
        wk->p0[i] = m->lumped[i] * wk->av[i];
        wk->p1[i] = wk->p2[i] = wk->p3[i] = wk->p4[i] = 0.0;
    }
    residual_products(m, wk->links, wk->av, wk->vv, g, wk->bv, wk->uu, wk->p0, wk->p1, wk->p2, wk->p3, wk->p4);
    /* p0 = M (g - y1 - w), p1 = M' v, p2 = M' g, p3 = K (u + lam u'), p4 = K' u */
    for (int32_t i = 0; i < e; ++i) res[i] = wk->p0[i] - qd * wk->p1[i] - wk->p3[i];
    double sq = 0.0, vq = 0.0, uq = 0.0;
    for (int32_t i = 0; i < N; ++i) {
        sq += S[i] * (wk->p0[i] - qd * wk->p1[i]);
        vq += wk->vv[i] * wk->p1[i];
    }
    for (int32_t i = 0; i < e; ++i) uq += wk->uu[i] * (wk->p2[i] - 0.5 * wk->p4[i]);
    res[e] = sq + 0.5 * vq + uq + load_q;
    if (m->geometric || m->curvature) res[e] -= elastic_forces(m, &t, wk->uu, wk->ud, res);
    return DRC_PLANT_OK;
}

/* GeneralizedAlpha._refresh: matrix = M_gen + cg C_t + cb K_t at (x, v) (FourBar.tangent) */
static int32_t refresh(const DrcPlantModel *m, Work *wk, const double *x, const double *v, double h,
                       double *state_h, double *matrix) {
    int32_t N = m->n_full, e = m->n_free, n = e + 1;
    Trig t;
    int32_t code = link_trig(m, x[e], &t);
    if (code) { wk->fail_q = x[e]; return code; }
    double r[3][3][NCOEF];
    configuration(m, &t, 3, r, wk->S, wk->Sp);
    element_matrices(m, r, 3, wk->links);
    const double *S = wk->S, *Sp = wk->Sp, *g = m->gravity;
    double qd = v[e], eta = m->eta, lam = m->lam;
    double *vv = wk->vv, *uu = wk->uu, *ud = wk->bv;
    for (int32_t i = 0; i < N; ++i) {
        int free_ = i < e;
        ud[i] = free_ ? v[i] : 0.0;
        uu[i] = free_ ? x[i] : 0.0;
        vv[i] = S[i] * qd + ud[i];
    }
    /* t0 = M v, t1 = M S, t2 = M S', t3 = M' v, t4 = M' S, t5 = M g, t6 = M' g, t7 = M'' g,
     * p0 = K' u, p1 = K' u', p2 = K'' u */
    double *mv = wk->t0, *ms = wk->t1, *msp = wk->t2, *mpv = wk->t3, *mps = wk->t4, *fg = wk->t5, *mpg = wk->t6,
           *mppg = wk->t7, *kpu = wk->p0, *kpud = wk->p1, *kppu = wk->p2;
    for (int32_t i = 0; i < N; ++i) {
        double l = m->lumped[i];
        mv[i] = l * vv[i]; ms[i] = l * S[i]; msp[i] = l * Sp[i]; fg[i] = l * g[i];
        mpv[i] = mps[i] = mpg[i] = mppg[i] = kpu[i] = kpud[i] = kppu[i] = 0.0;
    }
    Product p[11] = {{0, vv, mv}, {0, S, ms}, {0, Sp, msp}, {1, vv, mpv}, {1, S, mps}, {0, g, fg}, {1, g, mpg},
                     {2, g, mppg}, {4, uu, kpu}, {4, ud, kpud}, {5, uu, kppu}};
    apply(m, wk->links, p, 11);
    size_t ee = (size_t)e * e;
    memset(wk->mee, 0, ee * sizeof(double));
    memset(wk->mpee, 0, ee * sizeof(double));
    memset(wk->kee, 0, ee * sizeof(double));
    assemble_ee(m, wk->links, 0, wk->mee);
    for (int32_t i = 0; i < e; ++i) wk->mee[(size_t)i * e + i] += m->lumped[i];
    assemble_ee(m, wk->links, 1, wk->mpee);
    assemble_ee(m, wk->links, 3, wk->kee);
    double kqq = 0.0, *gee = wk->gee, *gc = wk->gc, *gq = wk->gq;
    int nonlinear = m->geometric || m->curvature;   /* gee, gq, kqq: the sum of both terms' */
    if (nonlinear) {
        memset(gee, 0, ee * sizeof(double));
        memset(gc, 0, ee * sizeof(double));
        memset(gq, 0, (size_t)N * sizeof(double));
        elastic_terms(m, &t, uu, ud, gee, gc, gq, &kqq);
    }

    double am = m->alpha_m, af = m->alpha_f;
    double scale = (1.0 - af) / (1.0 - am);
    double cg = h * m->gamma * scale, cb = h * h * m->beta * scale;
    /* M_gen, C_t, K_t entry by entry, combined as Python's mass + cg * damping + cb * stiffness */
    for (int32_t i = 0; i < e; ++i) {
        for (int32_t j = 0; j < e; ++j) {
            size_t k = (size_t)i * e + j;
            double ct = (qd * wk->mpee[k] + eta * wk->mee[k]) + lam * wk->kee[k];
            double kt = wk->kee[k];
            if (m->geometric) ct += gc[k];
            if (nonlinear) kt += gee[k];
            matrix[(size_t)i * n + j] = wk->mee[k] + cg * ct + cb * kt;
        }
    }
    double kt_last = 0.0, sms = 0.0, ct_last = 0.0;
    for (int32_t i = 0; i < N; ++i) sms += S[i] * ms[i];
    for (int32_t i = 0; i < N; ++i) ct_last += S[i] * (mps[i] + 2.0 * msp[i]);
    ct_last = qd * ct_last;
    for (int32_t i = 0; i < e; ++i) {
        double mpeud = mpv[i] - qd * mps[i];
        double ct_col = mpv[i] + qd * mps[i] + 2.0 * qd * msp[i];
        double ct_row = qd * mps[i] - mpv[i] + eta * ms[i];
        double kt_row = kpu[i] - mpg[i];
        double kt_col = kt_row + lam * kpud[i] + eta * mpeud;
        if (nonlinear) { kt_row += gq[i]; kt_col += gq[i]; }
        matrix[(size_t)i * n + e] = ms[i] + cg * ct_col + cb * kt_col;
        matrix[(size_t)e * n + i] = ms[i] + cg * ct_row + cb * kt_row;
    }
    double a = 0.0, b = 0.0, c = 0.0;
    for (int32_t i = 0; i < N; ++i) {
        double meud = mv[i] - qd * ms[i], mpeud = mpv[i] - qd * mps[i];
        a += Sp[i] * (fg[i] - eta * meud);
        b += S[i] * (mpg[i] - eta * mpeud);
    }
    for (int32_t i = 0; i < e; ++i) c += uu[i] * (mppg[i] - 0.5 * kppu[i]);
    kt_last = -(a + b + c);
    if (nonlinear) kt_last += kqq;
    matrix[(size_t)e * n + e] = sms + cg * ct_last + cb * kt_last;
    *state_h = h;
    drc_plant_invalidate(wk->base);
    return DRC_PLANT_OK;
}

/* ------------------------------------------------------------------- linear algebra */

static int lu_factor(double *a, int32_t *piv, int32_t n) {
    for (int32_t k = 0; k < n; ++k) {
        int32_t p = k;
        double best = fabs(a[(size_t)k * n + k]);
        for (int32_t i = k + 1; i < n; ++i) {
            double v = fabs(a[(size_t)i * n + k]);
            if (v > best) { best = v; p = i; }
        }
        piv[k] = p;
        if (best == 0.0) return 0;   /* singular, as LAPACK reports it (a NaN pivot runs on: NaN results) */
        if (p != k)
            for (int32_t j = 0; j < n; ++j) {
                double tmp = a[(size_t)k * n + j]; a[(size_t)k * n + j] = a[(size_t)p * n + j]; a[(size_t)p * n + j] = tmp;
            }
        double inv = 1.0 / a[(size_t)k * n + k];
        for (int32_t i = k + 1; i < n; ++i) {
            double *row = a + (size_t)i * n, *top = a + (size_t)k * n;
            double f = row[k] * inv;
            row[k] = f;
            if (f != 0.0) for (int32_t j = k + 1; j < n; ++j) row[j] -= f * top[j];
        }
    }
    return 1;
}

/* The inverse of a matrix factorized by lu_factor (a = its factors, row-major; P a0 = L U) into the
 * blocked layout of inv_apply: X = U^-1 L^-1 P by row operations on the permuted identity (each a
 * contiguous row of n: the inner loops vectorize). `x` is n x n scratch. */
static void lu_inverse(const double *a, const int32_t *piv, int32_t n, double *x, double *blocked) {
    memset(x, 0, (size_t)n * n * sizeof(double));
    int32_t perm[n];
    for (int32_t i = 0; i < n; ++i) perm[i] = i;
    for (int32_t k = 0; k < n; ++k) { int32_t t = perm[k]; perm[k] = perm[piv[k]]; perm[piv[k]] = t; }
    for (int32_t i = 0; i < n; ++i) x[(size_t)i * n + perm[i]] = 1.0;
    for (int32_t k = 0; k < n; ++k) {   /* L^-1: unit lower triangular */
        const double *xk = x + (size_t)k * n;
        for (int32_t i = k + 1; i < n; ++i) {
            double f = a[(size_t)i * n + k];
            if (f == 0.0) continue;
            double *xi = x + (size_t)i * n;
            for (int32_t j = 0; j < n; ++j) xi[j] -= f * xk[j];
        }
    }
    for (int32_t k = n - 1; k >= 0; --k) {   /* U^-1 */
        double *xk = x + (size_t)k * n, d = a[(size_t)k * n + k];
        for (int32_t j = 0; j < n; ++j) xk[j] /= d;
        for (int32_t i = 0; i < k; ++i) {
            double f = a[(size_t)i * n + k];
            if (f == 0.0) continue;
            double *xi = x + (size_t)i * n;
            for (int32_t j = 0; j < n; ++j) xi[j] -= f * xk[j];
        }
    }
    memset(blocked, 0, inv_size(n) * sizeof(double));
    for (int32_t i = 0; i < n; ++i)
        for (int32_t j = 0; j < n; ++j)
            blocked[((size_t)(i / INV_B) * n + j) * INV_B + i % INV_B] = x[(size_t)i * n + j];
}

/* y = X f for X in the blocked layout of lu_inverse (y and f n, distinct): each y[i] sums
 * X[i][j] f[j] in the order j = 0..n-1, as a dot product would, with INV_B of them at a time */
static void inv_apply(const double *blocked, int32_t n, const double *f, double *y) {
    for (int32_t b = 0; b * INV_B < n; ++b) {
        const double *p = blocked + (size_t)b * n * INV_B;
        double acc[INV_B] = {0.0};
        for (int32_t j = 0; j < n; ++j) {
            double fj = f[j];
            for (int r = 0; r < INV_B; ++r) acc[r] += p[(size_t)j * INV_B + r] * fj;
        }
        int32_t rows = n - b * INV_B < INV_B ? n - b * INV_B : INV_B;
        for (int r = 0; r < rows; ++r) y[b * INV_B + r] = acc[r];
    }
}

/* GeneralizedAlpha._inverse_for: the inverse iteration matrix with the drive's slope on the crank
 * (blocked, for inv_apply); two slots (the slope is the drive's d or 0 when the torque saturates) */
static const double *factor_for(const DrcPlantModel *m, double *work, Work *wk, int32_t *iwork, const double *state_h,
                                const double *matrix, double slope) {
    int32_t n = m->n_free + 1;
    for (int s = 0; s < 2; ++s)
        if (work[2 * s] != 0.0 && work[2 * s + 1] == slope) return wk->inv[s];
    int s = (int)work[4];
    work[4] = 1 - s;
    double *a = wk->lu;
    memcpy(a, matrix, (size_t)n * n * sizeof(double));
    double scale = (1.0 - m->alpha_f) / (1.0 - m->alpha_m);
    a[(size_t)n * n - 1] += *state_h * m->gamma * scale * slope;
    work[2 * s] = 0.0;
    if (!lu_factor(a, iwork, n)) return NULL;
    lu_inverse(a, iwork, n, wk->scratch, wk->inv[s]);
    work[2 * s] = 1.0;
    work[2 * s + 1] = slope;
    return wk->inv[s];
}

/* ---------------------------------------------------------------------------- the servo */

typedef struct { double e0, t0, d, high, low; } Drive;

static double measure(const DrcPlantModel *m, double q) {
    return m->count != 0.0 ? m->count * nearbyint(q / m->count) : q;   /* round half to even, as Python */
}

static double ripple(const DrcPlantModel *m, double q) {
    return m->ripple_amplitude != 0.0 ? m->ripple_amplitude * sin(m->ripple_periods * q) : 0.0;
}

/* Servo.end_torque: step-end torque and -dT/domega1 */
static double end_torque(const DrcPlantModel *m, const Drive *d, double omega1, double *slope) {
    double unclipped = d->t0 - d->d * omega1, limit = m->torque_limit;
    if (unclipped > limit) { *slope = 0.0; return d->high; }
    if (unclipped < -limit) { *slope = 0.0; return d->low; }
    *slope = d->d;
    return unclipped;
}

/* ------------------------------------------------------------------------ the integrator */

enum { S_SERVO = 5 };   /* state offsets in units of n, then servo fields */

/* GeneralizedAlpha.step with the servo's implicit drive (Plant._advance_nonlinear without the halving) */
static int32_t alpha_step(const DrcPlantModel *m, double *state, double *work, Work *wk, int32_t *iwork,
                          int level, double load_q, double *info) {
    int32_t e = m->n_free, n = e + 1;
    const double *dc = m->drive[level];
    double h = dc[DRIVE_H];
    double *X = state, *V = state + n, *ACC = state + 2 * n, *PREV = state + 3 * n, *A = state + 4 * n;
    double *servo = state + 5 * n, *state_h = servo + DRC_PLANT_SERVO_FIELDS, *matrix = state_h + 1;
    Drive drive = {0};
    if (m->servo_on) {   /* Servo.prepare */
        double integral = servo[0], torque = servo[1], omega_ref = servo[4];
        double e0 = omega_ref - V[e];
        drive.e0 = e0;
        drive.t0 = dc[DRIVE_P10] * integral + dc[DRIVE_P11] * torque + dc[DRIVE_T_E0] * e0 + dc[DRIVE_T_E1] * omega_ref;
        drive.d = dc[DRIVE_T_E1];
        double limit = m->torque_limit;
        drive.high = limit + (torque - limit) * dc[DRIVE_DECAY];
        drive.low = -limit + (torque + limit) * dc[DRIVE_DECAY];
    }
    double am = m->alpha_m, af = m->alpha_f, gamma = m->gamma, beta = m->beta;
    double scale = (1.0 - af) / (1.0 - am);
    double c_acc = af / (1.0 - am), c_a = am / (1.0 - am);
    double cx_a = h * h * (0.5 - beta), cx_known = h * h * beta, cv_a = h * (1.0 - gamma), cv_known = h * gamma;
    double dx_dacc = h * h * beta * scale, dv_dacc = h * gamma * scale;
    double *xk = wk->xk, *vk = wk->vk, *ak = wk->ak, *pred = wk->pred, *acc = wk->acc, *x = wk->x, *v = wk->v;
    for (int32_t i = 0; i < n; ++i) {
        ak[i] = c_acc * ACC[i] - c_a * A[i];
        xk[i] = X[i] + h * V[i] + cx_a * A[i] + cx_known * ak[i];
        vk[i] = V[i] + cv_a * A[i] + cv_known * ak[i];
        pred[i] = ACC[i] + m->extrapolate * (ACC[i] - PREV[i]);
    }
    int32_t code;
    if (*state_h == 0.0 || *state_h != h) {
        for (int32_t i = 0; i < n; ++i) { x[i] = xk[i] + dx_dacc * pred[i]; v[i] = vk[i] + dv_dacc * pred[i]; }
        if ((code = refresh(m, wk, x, v, h, state_h, matrix))) return code;
        info[6] += 1.0;
    }
    double tol_acc = m->tol / dx_dacc, size = INFINITY;
    int32_t limit = 0, iteration = 0;
    int attempt;
    for (attempt = 0; attempt < 3; ++attempt) {
        memcpy(acc, attempt == 0 ? pred : ACC, (size_t)n * sizeof(double));
        double previous = INFINITY;
        int finite_x = 1;
        limit = m->max_iter * (1 + attempt);
        for (iteration = 1; iteration <= limit; ++iteration) {
            for (int32_t i = 0; i < n; ++i) { x[i] = xk[i] + dx_dacc * acc[i]; v[i] = vk[i] + dv_dacc * acc[i]; }
            if ((code = residual(m, wk, x, v, acc, load_q, wk->corr))) return code;
            double slope = 0.0;
            if (m->servo_on) wk->corr[e] += end_torque(m, &drive, v[e], &slope);
            const double *inverse = factor_for(m, work, wk, iwork, state_h, matrix, slope);
            if (!inverse) return DRC_PLANT_SINGULAR;
            inv_apply(inverse, n, wk->corr, wk->sol);
            memcpy(wk->corr, wk->sol, (size_t)n * sizeof(double));
            size = 0.0;
            for (int32_t i = 0; i < n; ++i) {
                acc[i] += wk->corr[i];
                double s = fabs(wk->corr[i]);
                if (s > size || isnan(s)) size = s;
            }
            if (size <= tol_acc) break;
            if (isnan(size)) {   /* Python iterates on to its limit with NaN and then sees a NaN x */
                finite_x = 0;
                iteration = limit;
                break;
            }
            if (size > m->refresh_ratio * previous && attempt == 0) break;
            previous = size;
        }
        info[5] += iteration > limit ? limit : iteration;
        if (size <= tol_acc) break;
        /* at the iterate unless it ran away from the step start (GeneralizedAlpha.step, REFRESH_REACH) */
        for (int32_t i = 0; i < n && finite_x; ++i) finite_x = isfinite(x[i]) && fabs(x[i] - X[i]) <= m->refresh_reach;
        code = finite_x ? refresh(m, wk, x, v, h, state_h, matrix) : refresh(m, wk, X, V, h, state_h, matrix);
        if (code) return code;
        info[6] += 1.0;
    }
    if (attempt == 3) {
        info[1] = size * dx_dacc; info[2] = h; info[3] = limit;
        return DRC_PLANT_CONVERGENCE;
    }
    for (int32_t i = 0; i < n; ++i) {
        A[i] = ak[i] + scale * acc[i];
        PREV[i] = ACC[i];
        X[i] = xk[i] + dx_dacc * acc[i];
        V[i] = vk[i] + dv_dacc * acc[i];
        ACC[i] = acc[i];
    }
    info[4] += 1.0;
    if (m->servo_on) {   /* Servo.advance */
        double omega1 = V[e], slope;
        double e1 = servo[4] - omega1;
        double torque = end_torque(m, &drive, omega1, &slope);
        if (slope != 0.0)
            servo[0] = dc[DRIVE_P00] * servo[0] + dc[DRIVE_P01] * servo[1] + dc[DRIVE_I_E0] * drive.e0 + dc[DRIVE_I_E1] * e1;
        else if ((torque > 0.0) != (e1 > 0.0))
            servo[0] += dc[DRIVE_KI_H] * 0.5 * (drive.e0 + e1);
        servo[1] = torque;
    }
    return DRC_PLANT_OK;
}

/* Plant._advance_nonlinear: one step, retried as two half steps down to h / 16 */
static int32_t advance(const DrcPlantModel *m, double *state, double *work, Work *wk, int32_t *iwork,
                       int level, double load_q, double *info) {
    int32_t code = alpha_step(m, state, work, wk, iwork, level, load_q, info);
    if (code == DRC_PLANT_OK || level >= DRC_PLANT_LEVELS - 1) return code;
    info[7] += 1.0;
    if ((code = advance(m, state, work, wk, iwork, level + 1, load_q, info))) return code;
    return advance(m, state, work, wk, iwork, level + 1, load_q, info);
}

/* ---------------------------------------------------------------------- test entry points */

/* The Newton residual f + b load_q - M_gen acc at (x, v), and the iteration matrix for step h at
 * (x, v): what the tests compare with FourBar.evaluate / tangent on drawn states. */
int32_t drc_plant_residual(const DrcPlantModel *m, double *work, const double *x, const double *v,
                           const double *acc, double load_q, double *res) {
    Work wk;
    layout(m->n_full, m->n_free, work, &wk);
    return residual(m, &wk, x, v, acc, load_q, res);
}

int32_t drc_plant_iteration_matrix(const DrcPlantModel *m, double *work, const double *x, const double *v,
                                   double h, double *matrix) {
    Work wk;
    double state_h;
    layout(m->n_full, m->n_free, work, &wk);
    return refresh(m, &wk, x, v, h, &state_h, matrix);
}

/* ------------------------------------------------------------------------------ outputs */

int32_t drc_plant_outputs(const DrcPlantModel *m, const double *state, double *work, double *out, double *info) {
    (void)work;
    int32_t e = m->n_free, n = e + 1;
    double q = state[e], qd = state[n + e];
    Trig t;
    int32_t code = link_trig(m, q, &t);
    if (code) { info[0] = code; info[1] = q; return code; }
    for (int g = 0; g < 3; ++g) {   /* FourBar.strains_and_follower_angle */
        int l = m->gauge_links[g];
        const double *rows = m->gauges + (size_t)3 * e * g;
        double sum = 0.0;
        for (int32_t i = 0; i < e; ++i) sum += (rows[i] + t.c[l] * rows[e + i] + t.s[l] * rows[2 * e + i]) * state[i];
        out[2 + g] = sum;
    }
    out[0] = measure(m, q);
    out[1] = qd;
    out[5] = m->servo_on ? state[5 * n + 1] + ripple(m, q) : 0.0;
    out[6] = atan2(t.s[2], t.c[2]);
    return DRC_PLANT_OK;
}

int32_t drc_plant_step(DrcPlantCall *call) {
    const DrcPlantModel *m = call->model;
    double *state = call->state, *work = call->work, *info = call->info;
    double h = call->h, q_ref_start = call->q_ref_start, q_ref_end = call->q_ref_end;
    double disturbance = call->disturbance;
    int32_t count = call->count;
    int32_t e = m->n_free, n = e + 1;
    Work wk;
    layout(m->n_full, e, work, &wk);
    info[0] = info[1] = info[2] = info[3] = 0.0;
    if (count < 1 || !(h > 0.0) || m->drive[0][DRIVE_H] != h) { info[0] = DRC_PLANT_BAD_CALL; return DRC_PLANT_BAD_CALL; }
    double *servo = state + 5 * n;
    for (int32_t j = 1; j <= count; ++j) {   /* Plant.step: fine interpolation of the reference */
        double reference = j == count ? q_ref_end : q_ref_start + (q_ref_end - q_ref_start) * ((double)j / count);
        double q = state[e];
        double external = disturbance + ripple(m, q);
        if (m->servo_on) {   /* Servo.sample */
            const double *dc = m->drive[0];
            if (m->feedforward) {
                double decay = dc[DRIVE_FF_DECAY];
                servo[2] = decay * servo[2] + (1.0 - decay) * (reference - servo[3]) / h;
            }
            servo[3] = reference;
            servo[4] = m->Kpp * (reference - measure(m, q)) + servo[2];
        }
        int32_t code = advance(m, state, work, &wk, call->iwork, 0, external, info);
        if (code) {
            info[0] = code;
            if (code == DRC_PLANT_ASSEMBLY || code == DRC_PLANT_DIVERGED) info[1] = wk.fail_q;
            return code;
        }
    }
    int32_t code = drc_plant_outputs(m, state, work, call->out, info);
    if (!code) call->q_ref_start = q_ref_end;   /* the next step starts from this one's reference */
    return code;
}
