/* Explicit Reference Governor runtime in C99 (see erg.h and docs/governor.md).
 *
 * Mirrors erg.Governor.step operation for operation where that is cheap (the
 * same trial sequence, the same clamps, the same caching of Gamma at the
 * accepted trial), so the double build returns the Python runtime's v to
 * rounding (tests/erg/test_c_equivalence.py).  Sums run in another order than
 * numpy's BLAS; that changes the last bits only.
 *
 * Step:  x_model = S (x - offset) (+ U z, the observer), e = x_model - x_bar(v),
 * V_i = e^T P_i e, margin_i = Gamma_i(v) - V_i, Delta = kappa max(min_i margin_i, 0),
 * h = min(dt Delta, max(||p_des - v||, eta)), and the trials v + t rho,
 * t = h, h/2, ..., accepted at the first t where every margin is > 0 (in
 * the single-precision build: >= the rounding bound eps_i below).
 *
 * Single precision (-DERG_REAL=float): the initialisation runs in double
 * (once), the step in float.  A trial is accepted only if, for every
 * constraint, the computed margin m^ = Gamma^ - V^ satisfies m^ >= eps with
 *
 *   eps = 2 (eps_Gamma + eps_V + u (|Gamma^| + |V^|)),  u = 2^-24,
 *
 * where eps_Gamma and eps_V bound |Gamma^ - Gamma| and |V^ - V| from the
 * standard model fl(a op b) = (a op b)(1 + d), |d| <= u, with
 * g(K) = K u / (1 - K u), for the stored (rounded) trial reference v^:
 *
 *   e^ = x_model^ - x_bar(v^), componentwise error de <= g(n + 16) (mx + 2 (|E||v| + |e0|
 *        + t |E||rho|) + |e^|), mx = |S| (|x| + |offset|) + |U| |z| (terms of x_model);
 *   eps_V = g(n(n+1)/2 + 3) s ||e^||^2 + s (2 ||e^|| de + de^2),   s = sum |P_jk|;
 *   wall:  ds <= g(16) (|H||v| + |h0| + t |H||rho| + |s^|), a = max(s^, 0),
 *          eps_Gamma = q (1 + g(4)) (g(4) a^2 + (2 a + ds) ds),  q = 1 / (c_x^T P^-1 c_x);
 *   cylinder: the threshold certified is that of the tangent half-space whose
 *          normal is the computed offset w^ normalised exactly (any unit normal
 *          gives a half-space that excludes the cylinder, so a valid Gamma);
 *          dh <= g(3) (||w^|| + r) + dw_x + dw_y, f^ = ||w^||^2 / w^T M w^ has
 *          relative error <= phi = 2 g(8) k + g(3), k = max(1, (|M00| + |M11| + |M01|) / lmin(M)),
 *          eps_Gamma = f^ / (1 - phi) ((phi + g(4)) a^2 + (2 a + dh) dh),  a = max(h^, 0).
 *
 * The factor 2 covers the rounding of the bounds themselves and the double
 * rounding of the tables (~1e-16, far below u).  Then Gamma_i(v^) - V_i(x, v^)
 * >= 0 holds exactly for the model state the step used: rounding cannot turn
 * a certified step into a crossing.  The bounds are checked against a double
 * evaluation in tests/erg/test_c_float.py.
 */
#include "erg.h"

#include <math.h>

#define ERG_CAT_(a, b) a##b
#define ERG_CAT(a, b) ERG_CAT_(a, b)
#define ERG_IS_SINGLE_float 1
#if ERG_CAT(ERG_IS_SINGLE_, ERG_REAL)
#define ERG_SINGLE 1
#define RSQRT(x) sqrtf(x)
#define RFABS(x) fabsf(x)
#define ERG_TINY 1e-37f
#define ERG_TAYLOR 9
#else
#define ERG_SINGLE 0
#define RSQRT(x) sqrt(x)
#define RFABS(x) fabs(x)
#define ERG_TINY 1e-300
#define ERG_TAYLOR 16
#endif
#define R(x) ((erg_real)(x))

static erg_real rhypot(erg_real x, erg_real y) { return RSQRT(x * x + y * y); }
#define RHYPOT(x, y) rhypot(x, y)
#define NMAX ERG_MAX_STATES
#define MMAX ERG_MAX_CONSTRAINTS
#define ERG_MAGIC 0x45524731u /* "ERG1" */
#define FENCE(g) ((g)->cons[(g)->fi])      /* the constraints in force (without the cell's walls) */
#define TARGET(g) ((g)->cons[1 - (g)->fi]) /* the pending update */

const erg_options ERG_DEFAULT_OPTIONS = {0.0, ERG_DEFAULT_MAX_BISECTIONS};

static const double U_FLOAT = 5.9604644775390625e-08; /* 2^-24 */

static double gamma_k(double k) { return k * U_FLOAT / (1.0 - k * U_FLOAT); }

static int finite_all(const double *a, int len) {
    int i;
    if (len > 0 && !a) return 0;
    for (i = 0; i < len; ++i)
        if (!isfinite(a[i])) return 0;
    return 1;
}

/* Cholesky L L^T of the symmetric (n, n) P (row-major); 0 on success. */
static int cholesky(const double *P, int n, double *L) {
    int i, j, k;
    for (i = 0; i < n * n; ++i) L[i] = 0.0;
    for (j = 0; j < n; ++j) {
        double d = P[j * n + j];
        for (k = 0; k < j; ++k) d -= L[j * n + k] * L[j * n + k];
        if (!(d > 0.0)) return 1;
        L[j * n + j] = sqrt(d);
        for (i = j + 1; i < n; ++i) {
            double s = P[i * n + j];
            for (k = 0; k < j; ++k) s -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = s / L[j * n + j];
        }
    }
    return 0;
}

/* M = C P^-1 C^T (3, 3) from the Cholesky factor L of P. */
static void cpc(const double *C, const double *L, int n, double M[9]) {
    double Y[3 * NMAX];
    int r, i, k;
    for (r = 0; r < 3; ++r) {
        for (i = 0; i < n; ++i) {
            double s = C[r * n + i];
            for (k = 0; k < i; ++k) s -= L[i * n + k] * Y[r * NMAX + k];
            Y[r * NMAX + i] = s / L[i * n + i];
        }
    }
    for (r = 0; r < 3; ++r)
        for (i = 0; i < 3; ++i) {
            double s = 0.0;
            for (k = 0; k < n; ++k) s += Y[r * NMAX + k] * Y[i * NMAX + k];
            M[r * 3 + i] = s;
        }
}

static void zero_bytes(void *p, unsigned long size) {
    unsigned char *c = (unsigned char *)p;
    unsigned long i;
    for (i = 0; i < size; ++i) c[i] = 0;
}

/* The constraint record: geometry in double, its normalised form in erg_real. */
static void fence_con(erg_con *k, int kind, int src, const double *c, double d, const double *center, double radius,
                      double grown) {
    int j;
    zero_bytes(k, sizeof *k);
    k->kind = kind;
    k->src = src;
    if (kind == 0) {
        double norm = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        for (j = 0; j < 3; ++j) {
            k->c[j] = c[j];
            k->ch[j] = R(c[j] / norm);
        }
        k->d = d;
        k->dh = R(d / norm);
    } else {
        k->center[0] = center[0];
        k->center[1] = center[1];
        k->radius = radius;
        k->grown = grown;
        k->cen[0] = R(center[0]);
        k->cen[1] = R(center[1]);
        k->rgd = radius + grown;
        k->rg = R(k->rgd);
    }
}

/* Rounding bound of the cylinder threshold with certificate source i (float build; see above). */
static void src_phi(erg_governor *g, int i, const double M[9]) {
    double a = M[0], d = M[4], o = M[1], lmin, kap, phi;
    lmin = 0.5 * (a + d) - sqrt(0.25 * (a - d) * (a - d) + o * o);
    kap = lmin > 0.0 ? (fabs(a) + fabs(d) + fabs(o)) / lmin : 1e30;
    if (kap < 1.0) kap = 1.0;
    phi = 2.0 * gamma_k(8.0) * kap + gamma_k(3.0);
    g->src_phi[i] = R(phi < 0.25 ? phi * (1.0 + 4.0 * U_FLOAT) : 1e30);
}

/* A constraint's rows of the step's tables, in double and rounded once (as erg_init's): wall
 * H = c_hat^T G, h0 = c_hat . g0 + d_hat, 1/q = 1 / (c_hat^T C P^-1 C^T c_hat); cylinder h0 = g0 - o. */
static void con_tables(erg_governor *g, erg_con *k) {
    int j, sl = k->src >= 0 ? k->src : ERG_MAX_CONSTRAINTS + (-1 - k->src);
    const double *M = g->srcMd + 9 * sl;
    if (k->kind == 0) {
        double norm = sqrt(k->c[0] * k->c[0] + k->c[1] * k->c[1] + k->c[2] * k->c[2]), ch[3], q = 0.0;
        int r, c;
        for (j = 0; j < 3; ++j) ch[j] = k->c[j] / norm;
        for (r = 0; r < 3; ++r)
            for (c = 0; c < 3; ++c) q += ch[r] * M[r * 3 + c] * ch[c];
        for (j = 0; j < 3; ++j) k->tH[j] = R(ch[0] * g->Gd[j] + ch[1] * g->Gd[3 + j] + ch[2] * g->Gd[6 + j]);
        k->th0[0] = R(ch[0] * g->g0d[0] + ch[1] * g->g0d[1] + ch[2] * g->g0d[2] + k->d / norm);
        k->tinvq = R(1.0 / q);
    } else {
        k->th0[0] = R(g->g0d[0] - k->center[0]);
        k->th0[1] = R(g->g0d[1] - k->center[1]);
    }
}

/* C P^-1 C^T, packed P and the rounding constants of certificate slot sl from P (n, n) (double); 1 unless P
 * is finite, symmetric and positive definite. */
static int load_source(erg_governor *g, int sl, const double *P, const erg_bundle *b) {
    double L[NMAX * NMAX], M[9], scale = 1.0, sigma = 0.0;
    int n = g->n, r, c, p = 0, j;
    for (j = 0; j < n * n; ++j)
        if (fabs(P[j]) > scale) scale = fabs(P[j]);
    for (r = 0; r < n; ++r)
        for (c = 0; c < n; ++c) {
            if (!isfinite(P[r * n + c]) || !(fabs(P[r * n + c] - P[c * n + r]) <= 1e-9 * scale)) return 1;
            sigma += fabs(P[r * n + c]);
        }
    if (cholesky(P, n, L)) return 1;
    cpc(b->C, L, n, M);
    for (r = 0; r < n; ++r)
        for (c = r; c < n; ++c) g->srcPp[sl * ERG_N_PACKED + p++] = R(r == c ? P[r * n + r] : P[r * n + c] + P[c * n + r]);
    for (j = 0; j < 9; ++j) {
        g->srcM[sl * 9 + j] = R(M[j]);
        g->srcMd[sl * 9 + j] = M[j];
    }
    g->src_pabs[sl] = R(sigma * (1.0 + 4.0 * U_FLOAT));
    src_phi(g, sl, M);
    return 0;
}

#define ERG_MAP_RTOL 1e-8   /* erg.bundle.MAP_RTOL: state map against the model */
#define ERG_BLOCK_RTOL 1e-7 /* erg.bundle.BLOCK_RTOL: equilibrium map against the model */

static double max_abs(const double *a, int len, double floor) {
    int i;
    for (i = 0; i < len; ++i)
        if (fabs(a[i]) > floor) floor = fabs(a[i]);
    return floor;
}

/* s = C^+ y0 = C^T (C C^T)^-1 y0 (n); 1 when C C^T is singular */
static int pinv_c_y0(const double *C, int n, const double y0[3], double *s) {
    double M[9], Mi[9], det, scale;
    int r, c, j;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += C[r * n + j] * C[c * n + j];
            M[r * 3 + c] = t;
        }
    det = M[0] * (M[4] * M[8] - M[5] * M[7]) - M[1] * (M[3] * M[8] - M[5] * M[6]) + M[2] * (M[3] * M[7] - M[4] * M[6]);
    scale = max_abs(M, 9, 0.0);
    if (!(fabs(det) > 1e-12 * scale * scale * scale)) return 1;
    Mi[0] = (M[4] * M[8] - M[5] * M[7]) / det;
    Mi[1] = (M[2] * M[7] - M[1] * M[8]) / det;
    Mi[2] = (M[1] * M[5] - M[2] * M[4]) / det;
    Mi[3] = (M[5] * M[6] - M[3] * M[8]) / det;
    Mi[4] = (M[0] * M[8] - M[2] * M[6]) / det;
    Mi[5] = (M[2] * M[3] - M[0] * M[5]) / det;
    Mi[6] = (M[3] * M[7] - M[4] * M[6]) / det;
    Mi[7] = (M[1] * M[6] - M[0] * M[7]) / det;
    Mi[8] = (M[0] * M[4] - M[1] * M[3]) / det;
    for (j = 0; j < n; ++j) {
        double t = 0.0;
        for (r = 0; r < 3; ++r) t += C[r * n + j] * (Mi[r * 3] * y0[0] + Mi[r * 3 + 1] * y0[1] + Mi[r * 3 + 2] * y0[2]);
        s[j] = t;
    }
    return 0;
}

/* The equilibrium map (_check_blocks_agree): A E = -B and e0 = s - E u0, s = C^+ y0 (relative
 * ERG_BLOCK_RTOL); 1 when it is not the model's */
static int check_equilibrium_map(const erg_bundle *b, const double u0[3], const double *s) {
    int n = b->n_states, j, r, c;
    const double *A = b->A, *B = b->B, *E = b->E;
    double ref[NMAX], err = 0.0;
    for (r = 0; r < n; ++r)
        for (c = 0; c < 3; ++c) {
            double t = B[r * 3 + c];
            for (j = 0; j < n; ++j) t += A[r * n + j] * E[j * 3 + c];
            if (!(fabs(t) <= err)) err = fabs(t);
        }
    if (!(err <= ERG_BLOCK_RTOL * max_abs(B, 3 * n, 1.0))) return 1;
    for (j = 0; j < n; ++j) ref[j] = s[j] - (E[j * 3] * u0[0] + E[j * 3 + 1] * u0[1] + E[j * 3 + 2] * u0[2]);
    err = 0.0;
    for (j = 0; j < n; ++j)
        if (!(fabs(b->e0[j] - ref[j]) <= err)) err = fabs(b->e0[j] - ref[j]);
    return !(err <= ERG_BLOCK_RTOL * max_abs(ref, n, 1.0));
}

/* The velocity rows of a state map S = pinv([C; C A]) (not the position-velocity basis): C A S = [0 I3],
 * S in the range of O^T (S = O^T (S^T S)) and offset[3:] = -C A s, s = C^+ y0 (relative ERG_MAP_RTOL);
 * 1 when they are not the model's */
static int check_velocity_rows(const erg_bundle *b, const double *s) {
    int n = b->n_states, j, r, c;
    const double *A = b->A, *C = b->C, *S = b->S, *off = b->offset;
    double CA[3 * NMAX], g[6], ref[3], scale;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < n; ++c) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += C[r * n + j] * A[j * n + c];
            CA[r * NMAX + c] = t;
        }
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 6; ++c) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += CA[r * NMAX + j] * S[j * 6 + c];
            if (!(fabs(t - (c == r + 3 ? 1.0 : 0.0)) <= ERG_MAP_RTOL)) return 1;
        }
    scale = max_abs(S, 6 * n, 1.0); /* column c of S^T S in g */
    for (c = 0; c < 6; ++c) {
        for (r = 0; r < 6; ++r) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += S[j * 6 + r] * S[j * 6 + c];
            g[r] = t;
        }
        for (j = 0; j < n; ++j) {
            double t = 0.0;
            for (r = 0; r < 3; ++r) t += C[r * n + j] * g[r] + CA[r * NMAX + j] * g[r + 3];
            if (!(fabs(t - S[j * 6 + c]) <= ERG_MAP_RTOL * scale)) return 1;
        }
    }
    for (r = 0; r < 3; ++r) {
        double t = 0.0;
        for (j = 0; j < n; ++j) t -= CA[r * NMAX + j] * s[j];
        ref[r] = t;
    }
    scale = max_abs(ref, 3, 1.0);
    for (r = 0; r < 3; ++r)
        if (!(fabs(off[3 + r] - ref[r]) <= ERG_MAP_RTOL * scale)) return 1;
    return 0;
}

/* ERG_E_MODEL unless the state map and the equilibrium map are the model's, as erg.bundle checks them
 * (_check_blocks_agree, _check_state_map; the maps are erg.bundle.state_map_of and equilibrium_of):
 *   A E = -B and e0 = C^+ y0 - E u0 (relative ERG_BLOCK_RTOL; u0, y0 NULL: zero);
 *   C S = [I3 0] (1e-9) and offset[:3] = 0;
 *   S = I6 (the position-velocity basis): offset[3:] = 0;
 *   otherwise (S = pinv([C; C A])): C A S = [0 I3] (the velocity rows), S in the range of [C; C A]^T
 *   (S = O^T S^T S with O = [C; C A], which with O S = I6 holds exactly for S = pinv(O)) and
 *   offset[3:] = -C A C^+ y0 (relative ERG_MAP_RTOL).  C^+ = C^T (C C^T)^-1.  In double. */
static int check_model_maps(const erg_bundle *b) {
    int n = b->n_states, i, j, r, c, identity = (n == 6);
    const double *C = b->C, *S = b->S, *off = b->offset;
    double u0[3] = {0.0, 0.0, 0.0}, y0[3] = {0.0, 0.0, 0.0}, s[NMAX];
    for (i = 0; i < 3; ++i) {
        if (b->u0) u0[i] = b->u0[i];
        if (b->y0) y0[i] = b->y0[i];
    }
    if (pinv_c_y0(C, n, y0, s) || check_equilibrium_map(b, u0, s)) return ERG_E_MODEL;
    /* C S = [I3 0], offset[:3] = 0 */
    for (r = 0; r < 3; ++r) {
        if (!(fabs(off[r]) <= ERG_MAP_RTOL)) return ERG_E_MODEL;
        for (c = 0; c < 6; ++c) {
            double t = 0.0;
            for (j = 0; j < n; ++j) t += C[r * n + j] * S[j * 6 + c];
            if (!(fabs(t - (r == c ? 1.0 : 0.0)) <= 1e-9)) return ERG_E_MODEL;
        }
    }
    for (i = 0; identity && i < 36; ++i)
        if (!(fabs(S[i] - (i / 6 == i % 6 ? 1.0 : 0.0)) <= ERG_MAP_RTOL)) identity = 0;
    if (identity) {
        for (r = 3; r < 6; ++r)
            if (!(fabs(off[r]) <= ERG_MAP_RTOL)) return ERG_E_MODEL;
        return 0;
    }
    return check_velocity_rows(b, s) ? ERG_E_MODEL : 0;
}

/* The bundle's sizes and arrays: ERG_E_ABI, ERG_E_SIZE, ERG_E_NULL (an array a size needs) or
 * ERG_E_NONFINITE (a NaN or infinite number) */
static int check_arrays(const erg_bundle *b, const erg_options *opt) {
    int n = b->n_states, mw = b->n_walls, mc = b->n_cylinders, k = b->n_unmeasured, m;
    if (b->abi != ERG_ABI) return ERG_E_ABI;
    if (n < 3 || n > NMAX || mw < 0 || mc < 0 || mw + mc > MMAX || k < 0 || k > n) return ERG_E_SIZE;
    m = mw + mc;
    if (!b->A || !b->B || !b->C || !b->S || !b->offset || !b->E || !b->e0 || (m > 0 && !b->P) ||
        (mw > 0 && (!b->wall_c || !b->wall_d)) || (mc > 0 && (!b->cyl_center || !b->cyl_radius)) ||
        (k > 0 && !b->U))
        return ERG_E_NULL;
    if (!finite_all(b->A, n * n) || !finite_all(b->B, n * 3) || !finite_all(b->C, 3 * n) ||
        !finite_all(b->S, n * 6) || !finite_all(b->offset, 6) || !finite_all(b->E, n * 3) ||
        !finite_all(b->e0, n) || !finite_all(b->P, m * n * n) || !finite_all(b->wall_c, 3 * mw) ||
        !finite_all(b->wall_d, mw) || !finite_all(b->cyl_center, 2 * mc) || !finite_all(b->cyl_radius, mc) ||
        !finite_all(b->U, n * k) || !isfinite(b->kappa) || !isfinite(b->eta) || !isfinite(b->zeta) ||
        !isfinite(b->delta) || !isfinite(opt->circulation) || (b->u0 && !finite_all(b->u0, 3)) ||
        (b->y0 && !finite_all(b->y0, 3)))
        return ERG_E_NONFINITE;
    return 0;
}

/* The longest input delay tau [s] (0 without one) */
static double delay_tau(const erg_bundle *b) {
    double tau = 0.0;
    int i;
    for (i = 0; b->input_delay && i < 3; ++i)
        if (b->input_delay[i] > tau) tau = b->input_delay[i];
    return tau;
}

/* erg_init's refusals, before anything is written: the arrays (check_arrays), the ERG parameters
 * (ERG_E_PARAMETER), the model's maps (check_model_maps) and the input delay, whose ring must hold
 * tau at the model rate (erg.h, "Input delay"; ERG_E_DELAY) */
static int check_bundle(const erg_bundle *b, const erg_options *opt) {
    int rc = check_arrays(b, opt), i;
    if (rc) return rc;
    if (!(b->kappa > 0.0) || !(b->eta > 0.0) || !(b->zeta > b->delta) || !(b->delta >= 0.0) ||
        !(opt->circulation >= 0.0))
        return ERG_E_PARAMETER;
    if (check_model_maps(b)) return ERG_E_MODEL;
    if (!b->input_delay) return 0;
    if (!finite_all(b->input_delay, 3) || !isfinite(b->dt)) return ERG_E_NONFINITE;
    for (i = 0; i < 3; ++i)
        if (!(b->input_delay[i] >= 0.0)) return ERG_E_DELAY;
    if (!(b->dt > 0.0) || !(delay_tau(b) / b->dt + 3.0 <= (double)ERG_MAX_DELAY_STEPS)) return ERG_E_DELAY;
    return 0;
}

/* The input delay's constants (erg.delay.DelayPredictor): tau, each channel's pad tau - delay_j, the
 * model's A for the exponential over the delay and the rounding bounds of that exponential */
static void init_delay(erg_governor *g, const erg_bundle *b) {
    double tau = delay_tau(b);
    int n = b->n_states, i;
    g->has_delay = 1;
    g->dl_tau = R(tau);
    for (i = 0; i < 3; ++i) g->dl_pad[i] = R(tau - b->input_delay[i]);
    for (i = 0; i < n * n; ++i) g->Afull[(i / n) * NMAX + i % n] = R(b->A[i]);
    g->dl_g0 = R(2.5 * gamma_k(n + ERG_TAYLOR + 2.0));
    g->dl_gk = R(gamma_k(n + 1.0));
}

/* The sizes, the options, the ERG parameters and the rounding constants g(K) of the step's bounds */
static void init_parameters(erg_governor *g, const erg_bundle *b, const erg_options *opt) {
    int n = b->n_states;
    g->n = n;
    g->mw = b->n_walls;
    g->mc = b->n_cylinders;
    g->m = b->n_walls + b->n_cylinders;
    g->k = b->n_unmeasured;
    g->observer = b->observer ? 1 : 0;
    g->max_bisections = opt->max_bisections;
    g->kappa = R(b->kappa);
    g->eta = R(b->eta);
    g->zeta = R(b->zeta);
    g->delta = R(b->delta);
    g->inv_band = R(1.0 / (b->zeta - b->delta));
    g->circulation = R(opt->circulation);
    g->rb_e = R(gamma_k(n + 16.0));
    g->rb_v = R(gamma_k(n * (n + 1) / 2.0 + 3.0));
    g->rb_16 = R(gamma_k(16.0));
    g->rb_4 = R(gamma_k(4.0));
    g->rb_3 = R(gamma_k(3.0));
}

/* The state map x_model = S (x - offset) and the equilibrium map x_bar(v) = E v + e0 (erg.Governor's
 * _identity_map, _has_offset and _CB: p_dot = C A x + C B v, so the map subtracts C B v unless S = I) */
static void init_state_map(erg_governor *g, const erg_bundle *b) {
    int n = b->n_states, i, r, c;
    g->identity_map = (n == 6);
    for (i = 0; i < n * 6; ++i) {
        g->S[i] = R(b->S[i]);
        if (b->S[i] != ((i / 6 == i % 6) ? 1.0 : 0.0)) g->identity_map = 0;
    }
    for (i = 0; i < 6; ++i) {
        g->offset[i] = R(b->offset[i]);
        if (b->offset[i] != 0.0) g->has_offset = 1;
    }
    if (g->has_offset) g->identity_map = 0;
    g->has_cbv = 0;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c) {
            double s0 = 0.0;
            for (i = 0; i < n; ++i) s0 += b->C[r * n + i] * b->B[i * 3 + c];
            g->CB[3 * r + c] = R(s0);
            if (s0 != 0.0 && !g->identity_map) g->has_cbv = 1;
        }
    for (i = 0; i < n * 3; ++i) g->E[i] = R(b->E[i]);
    for (i = 0; i < n; ++i) g->e0[i] = R(b->e0[i]);
}

/* The equilibrium position p_bar(v) = G v + g0 (G = C E, g0 = C e0 + offset[:3]; in double in Gd,
 * g0d) and G^-1 when G is invertible (erg.Governor._G_inv) */
static void init_equilibrium(erg_governor *g, const erg_bundle *b) {
    int n = b->n_states, i, j, r, c;
    double G[9], g0[3], det;
    for (r = 0; r < 3; ++r) {
        double s0 = 0.0;
        for (c = 0; c < 3; ++c) {
            double s = 0.0;
            for (j = 0; j < n; ++j) s += b->C[r * n + j] * b->E[j * 3 + c];
            G[r * 3 + c] = s;
        }
        for (j = 0; j < n; ++j) s0 += b->C[r * n + j] * b->e0[j];
        g0[r] = s0 + b->offset[r];
    }
    det = G[0] * (G[4] * G[8] - G[5] * G[7]) - G[1] * (G[3] * G[8] - G[5] * G[6]) +
          G[2] * (G[3] * G[7] - G[4] * G[6]);
    for (i = 0; i < 9; ++i) g->G[i] = R(G[i]);
    for (i = 0; i < 3; ++i) g->g0[i] = R(g0[i]);
    for (i = 0; i < 9; ++i) g->Gd[i] = G[i];
    for (i = 0; i < 3; ++i) g->g0d[i] = g0[i];
    if (fabs(det) > 1e-9) {
        double adj[9];
        adj[0] = G[4] * G[8] - G[5] * G[7];
        adj[1] = G[2] * G[7] - G[1] * G[8];
        adj[2] = G[1] * G[5] - G[2] * G[4];
        adj[3] = G[5] * G[6] - G[3] * G[8];
        adj[4] = G[0] * G[8] - G[2] * G[6];
        adj[5] = G[2] * G[3] - G[0] * G[5];
        adj[6] = G[3] * G[7] - G[4] * G[6];
        adj[7] = G[1] * G[6] - G[0] * G[7];
        adj[8] = G[0] * G[4] - G[1] * G[3];
        for (i = 0; i < 9; ++i) g->Ginv[i] = R(adj[i] / det);
        g->has_ginv = 1;
    }
}

/* Wall i (c^T p + d >= 0, erg.margins): c_hat, d_hat, 1/q = 1 / (c_hat^T M c_hat) with M = C P^-1 C^T,
 * the margin's row H = c_hat^T G, h0 and the field's Fw, fw0; ERG_E_GEOFENCE (c = 0), ERG_E_CERTIFICATE */
static int init_wall(erg_governor *g, const erg_bundle *b, int i, const double M[9]) {
    const double *cw = b->wall_c + 3 * i, *G = g->Gd, *g0 = g->g0d;
    double norm = sqrt(cw[0] * cw[0] + cw[1] * cw[1] + cw[2] * cw[2]), ch[3], dh, q = 0.0;
    double ib = 1.0 / (b->zeta - b->delta);
    int j, r, c;
    if (!(norm > 0.0)) return ERG_E_GEOFENCE;
    for (j = 0; j < 3; ++j) ch[j] = cw[j] / norm;
    dh = b->wall_d[i] / norm;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c) q += ch[r] * M[r * 3 + c] * ch[c];
    if (!(q > 0.0)) return ERG_E_CERTIFICATE;
    g->inv_q[i] = R(1.0 / q);
    for (j = 0; j < 3; ++j) {
        g->c_hat[3 * i + j] = R(ch[j]);
        g->H[3 * i + j] = R(ch[0] * G[0 * 3 + j] + ch[1] * G[1 * 3 + j] + ch[2] * G[2 * 3 + j]);
        g->Fw[3 * i + j] = R(-ch[j] * ib);
    }
    g->d_hat[i] = R(dh);
    g->h0[i] = R(ch[0] * g0[0] + ch[1] * g0[1] + ch[2] * g0[2] + dh);
    g->fw0[i] = R((b->zeta - dh) * ib);
    return 0;
}

/* Constraint i, a vertical cylinder (erg.margins): centre, radius, the 2 x 2 block of M = C P^-1 C^T, the
 * rows H, h0 of its x and y offsets and the bound phi of its threshold (src_phi); ERG_E_GEOFENCE (r <= 0) */
static int init_cylinder(erg_governor *g, const erg_bundle *b, int i, const double M[9]) {
    int mw = b->n_walls, cy = i - mw, rx = mw + cy, ry = mw + b->n_cylinders + cy, j;
    const double *G = g->Gd, *g0 = g->g0d;
    double ox = b->cyl_center[2 * cy], oy = b->cyl_center[2 * cy + 1], rad = b->cyl_radius[cy];
    if (!(rad > 0.0)) return ERG_E_GEOFENCE;
    g->center[2 * cy] = R(ox);
    g->center[2 * cy + 1] = R(oy);
    g->radius[cy] = R(rad);
    g->zeta_c[cy] = R(b->zeta + rad);
    g->m00[cy] = R(M[0]);
    g->m11[cy] = R(M[4]);
    g->m01x2[cy] = R(2.0 * M[1]);
    for (j = 0; j < 3; ++j) {
        g->H[3 * rx + j] = R(G[0 * 3 + j]);
        g->H[3 * ry + j] = R(G[1 * 3 + j]);
    }
    g->h0[rx] = R(g0[0] - ox);
    g->h0[ry] = R(g0[1] - oy);
    g->cyl_phi[cy] = g->src_phi[i];
    return 0;
}

/* The constraints (erg.margins.Margins), each with its own certificate P_i in slot i (load_source:
 * symmetric positive definite, else ERG_E_CERTIFICATE), its wall's or cylinder's rows, and its record
 * in the fence in force; no cell, no pending update */
static int init_constraints(erg_governor *g, const erg_bundle *b) {
    int n = b->n_states, mw = b->n_walls, m = mw + b->n_cylinders, i, j, rc;
    for (i = 0; i < m; ++i) {
        if (load_source(g, i, b->P + (long)i * n * n, b)) return ERG_E_CERTIFICATE;
        g->p_abs[i] = g->src_pabs[i];
        g->pslot[i] = i;
        rc = i < mw ? init_wall(g, b, i, g->srcMd + 9 * i) : init_cylinder(g, b, i, g->srcMd + 9 * i);
        if (rc) return rc;
        fence_con(&FENCE(g)[i], i < mw ? 0 : 1, i, i < mw ? b->wall_c + 3 * i : 0, i < mw ? b->wall_d[i] : 0.0,
                  i < mw ? 0 : b->cyl_center + 2 * (i - mw), i < mw ? 0.0 : b->cyl_radius[i - mw], 0.0);
        con_tables(g, &FENCE(g)[i]);
    }
    g->m0 = m;
    g->n_fence = m;
    g->cell = -1;
    g->target_cell = -1;
    g->update_status = ERG_UPDATE_NONE;
    g->evading = -1;
    for (j = 0; j < NMAX; ++j) g->xm_last[j] = R(NAN);
    return 0;
}

/* The observer basis U (n, k) of the coordinates [p; p_dot] does not fix (erg.Governor._setup_observer):
 * orthonormal and orthogonal to the columns of S, else ERG_E_OBSERVER */
static int check_observer(const erg_bundle *b) {
    int n = b->n_states, k = b->n_unmeasured, i, j, r;
    for (i = 0; i < k; ++i)
        for (j = 0; j < k; ++j) {
            double s = 0.0;
            for (r = 0; r < n; ++r) s += b->U[r * k + i] * b->U[r * k + j];
            if (!(fabs(s - (i == j ? 1.0 : 0.0)) <= 1e-9)) return ERG_E_OBSERVER;
        }
    for (i = 0; i < k; ++i)
        for (j = 0; j < 6; ++j) {
            double s = 0.0, sn = 0.0;
            for (r = 0; r < n; ++r) {
                s += b->U[r * k + i] * b->S[r * 6 + j];
                sn += fabs(b->S[r * 6 + j]);
            }
            if (!(fabs(s) <= 1e-9 * (1.0 + sn))) return ERG_E_OBSERVER;
        }
    return 0;
}

/* The observer's tables: U, A_uu = U^T A U, U^T A S, U^T B, U^T E and U^T e0 */
static void init_observer(erg_governor *g, const erg_bundle *b) {
    int n = b->n_states, k = b->n_unmeasured, i, j, r, c;
    for (i = 0; i < n * k; ++i) g->U[i] = R(b->U[i]);
    for (i = 0; i < k; ++i) {
        double s;
        for (j = 0; j < k; ++j) {
            s = 0.0;
            for (r = 0; r < n; ++r) {
                double t = 0.0;
                for (c = 0; c < n; ++c) t += b->A[r * n + c] * b->U[c * k + j];
                s += b->U[r * k + i] * t;
            }
            g->Auu[i * NMAX + j] = R(s);
        }
        for (j = 0; j < 6; ++j) {
            s = 0.0;
            for (r = 0; r < n; ++r) {
                double t = 0.0;
                for (c = 0; c < n; ++c) t += b->A[r * n + c] * b->S[c * 6 + j];
                s += b->U[r * k + i] * t;
            }
            g->UAS[i * 6 + j] = R(s);
        }
        for (j = 0; j < 3; ++j) {
            double sb = 0.0, se = 0.0;
            for (r = 0; r < n; ++r) {
                sb += b->U[r * k + i] * b->B[r * 3 + j];
                se += b->U[r * k + i] * b->E[r * 3 + j];
            }
            g->UB[i * 3 + j] = R(sb);
            g->UE[i * 3 + j] = R(se);
        }
        s = 0.0;
        for (r = 0; r < n; ++r) s += b->U[r * k + i] * b->e0[r];
        g->Ue0[i] = R(s);
    }
}

int erg_init(erg_governor *g, const erg_bundle *b) { return erg_init_options(g, b, &ERG_DEFAULT_OPTIONS); }

/* erg.Governor.__init__: the checks of the bundle (check_bundle), then, on a zeroed governor, the delay,
 * the parameters, the state and equilibrium maps, the constraints and the observer, in that order (a
 * refusal on the way leaves g unusable: magic stays 0) */
int erg_init_options(erg_governor *g, const erg_bundle *b, const erg_options *opt) {
    int rc;
    if (!g) return ERG_E_NULL;
    g->magic = 0;
    if (!b || !opt) return ERG_E_NULL;
    rc = check_bundle(b, opt);
    if (rc) return rc;
    zero_bytes(g, sizeof *g);
    if (b->input_delay) init_delay(g, b);
    init_parameters(g, b, opt);
    init_state_map(g, b);
    init_equilibrium(g, b);
    rc = init_constraints(g, b);
    if (rc) return rc;
    if (b->n_unmeasured > 0) {
        rc = check_observer(b);
        if (rc) return rc;
        init_observer(g, b);
    }
    g->status = ERG_UNINITIALISED;
    g->magic = ERG_MAGIC;
    return 0;
}

void erg_reset(erg_governor *g, const double v0[3]) {
    int i;
    if (!g || g->magic != ERG_MAGIC) return;
    g->has_v = 0;
    if (v0 && isfinite(v0[0]) && isfinite(v0[1]) && isfinite(v0[2])) {
        for (i = 0; i < 3; ++i) g->v[i] = R(v0[i]);
        g->has_v = 1;
    }
    g->has_gamma = 0;
    g->z_valid = 0;
    g->has_sent = 0;
    g->dl_len = 0; /* erg.delay.DelayPredictor.reset: the reference in force before the history is v0 */
    g->dl_head = 0;
    g->dl_span = R(0);
    g->dl_started = g->has_v;
    for (i = 0; i < 3; ++i) g->dl_before[i] = g->v[i];
}

const char *erg_status_name(erg_status s) {
    switch (s) {
    case ERG_OK: return "ok";
    case ERG_HELD: return "held";
    case ERG_VIOLATION: return "violation";
    case ERG_INVALID_INPUT: return "invalid-input";
    case ERG_UNINITIALISED: return "uninitialised";
    case ERG_ERROR: return "error";
    case ERG_DELAY_FULL: return "delay-full";
    }
    return "error";
}

/* Phi = exp(Auu dt), Gint = int_0^dt exp(Auu s) ds: scaling, Taylor series, squaring. */
static void discretise(erg_governor *g, double dt) {
    erg_real T[NMAX * NMAX], X[NMAX * NMAX], W[NMAX * NMAX];
    erg_real *Phi = g->Phi, *Gi = g->Gint;
    erg_real norm = R(0), tau = R(dt);
    int k = g->k, i, j, l, s = 0, p;
    for (i = 0; i < k; ++i) {
        erg_real row = R(0);
        for (j = 0; j < k; ++j) row += RFABS(g->Auu[i * NMAX + j]);
        if (row > norm) norm = row;
    }
    while (norm * tau > R(0.5) && s < 1100) {
        tau *= R(0.5);
        ++s;
    }
    for (i = 0; i < k; ++i)
        for (j = 0; j < k; ++j) {
            erg_real id = R(i == j ? 1 : 0);
            X[i * NMAX + j] = g->Auu[i * NMAX + j] * tau;
            T[i * NMAX + j] = id;
            Phi[i * NMAX + j] = id;
            Gi[i * NMAX + j] = id;
        }
    for (p = 1; p <= ERG_TAYLOR; ++p) { /* T = X^p / p!; Phi += T; Gi += T / (p + 1) */
        for (i = 0; i < k; ++i)
            for (j = 0; j < k; ++j) {
                erg_real acc = R(0);
                for (l = 0; l < k; ++l) acc += T[i * NMAX + l] * X[l * NMAX + j];
                W[i * NMAX + j] = acc / R(p);
            }
        for (i = 0; i < k; ++i)
            for (j = 0; j < k; ++j) {
                T[i * NMAX + j] = W[i * NMAX + j];
                Phi[i * NMAX + j] += W[i * NMAX + j];
                Gi[i * NMAX + j] += W[i * NMAX + j] / R(p + 1);
            }
    }
    for (i = 0; i < k; ++i)
        for (j = 0; j < k; ++j) Gi[i * NMAX + j] *= tau;
    while (s-- > 0) { /* Gi <- Gi + Phi Gi, Phi <- Phi Phi */
        for (i = 0; i < k; ++i)
            for (j = 0; j < k; ++j) {
                erg_real a = R(0), c = R(0);
                for (l = 0; l < k; ++l) {
                    a += Phi[i * NMAX + l] * Gi[l * NMAX + j];
                    c += Phi[i * NMAX + l] * Phi[l * NMAX + j];
                }
                W[i * NMAX + j] = Gi[i * NMAX + j] + a;
                T[i * NMAX + j] = c;
            }
        for (i = 0; i < k; ++i)
            for (j = 0; j < k; ++j) {
                Gi[i * NMAX + j] = W[i * NMAX + j];
                Phi[i * NMAX + j] = T[i * NMAX + j];
            }
    }
    g->obs_dt = dt;
    g->obs_valid = 1;
}

/* x_model from y = x - offset (the measured part S y plus the predicted U z). */
static void model_state(erg_governor *g, const erg_real y[6], const erg_real v[3], double dt, erg_real *xm) {
    int n = g->n, k = g->k, i, j;
    for (i = 0; i < n; ++i) {
        erg_real s = R(0);
        for (j = 0; j < 6; ++j) s += g->S[i * 6 + j] * y[j];
        xm[i] = s;
    }
    if (k == 0) return;
    if (!g->observer || !g->z_valid) {
        for (i = 0; i < k; ++i) g->z[i] = g->UE[i * 3] * v[0] + g->UE[i * 3 + 1] * v[1] + g->UE[i * 3 + 2] * v[2] + g->Ue0[i];
    } else {
        erg_real f[NMAX], z[NMAX];
        if (!g->obs_valid || dt != g->obs_dt) discretise(g, dt);
        for (i = 0; i < k; ++i) {
            erg_real s = R(0);
            for (j = 0; j < 6; ++j) s += g->UAS[i * 6 + j] * (y[j] + g->y_prev[j]);
            f[i] = R(0.5) * s + (g->UB[i * 3] * g->v_prev[0] + g->UB[i * 3 + 1] * g->v_prev[1] +
                                 g->UB[i * 3 + 2] * g->v_prev[2]);
        }
        for (i = 0; i < k; ++i) {
            erg_real s = R(0);
            for (j = 0; j < k; ++j) s += g->Phi[i * NMAX + j] * g->z[j] + g->Gint[i * NMAX + j] * f[j];
            z[i] = s;
        }
        for (i = 0; i < k; ++i) g->z[i] = z[i];
    }
    if (g->observer) {
        g->z_valid = 1;
        for (j = 0; j < 6; ++j) g->y_prev[j] = y[j];
    }
    for (i = 0; i < n; ++i) {
        erg_real s = R(0);
        for (j = 0; j < k; ++j) s += g->U[i * k + j] * g->z[j];
        xm[i] += s;
    }
}

/* ------------------------------------------------------------------------------------------
 * Input delay: the C twin of erg.delay.DelayPredictor (erg.h, "Input delay"): the same ring rule,
 * the same sums of times (so, in the double build, the same pieces as the Python runtime).
 * ------------------------------------------------------------------------------------------ */

/* Times of the delay (piece lengths, spans) are erg_real: the float build does no double arithmetic
 * in erg_step (tests/erg/test_c_arm.py).  Its snapping tolerance is 64 u instead of erg.delay.SNAP,
 * which is below float resolution (a sum of equal steps must still snap to the delay). */
#if ERG_SINGLE
#define DL_SNAP R(3.814697265625e-06)
#else
#define DL_SNAP 1e-9 /* erg.delay.SNAP */
#endif
#define DL_CAP ERG_MAX_DELAY_STEPS
#define DL_AT(g, i) (((g)->dl_head + (i)) % DL_CAP) /* ring slot of the i-th entry, oldest first */

/* exp(A h) of the full model by scaling, Taylor series and squaring (the pattern of discretise);
 * float build: *err bounds ||computed - exact||_inf to first order (Taylor rounding and truncation,
 * then each squaring: d <- 2 N d + d^2 + g(n + 1) N^2, N the computed norm). */
static void expm_full(const erg_governor *g, erg_real h, erg_real *Phi, erg_real *err) {
    erg_real T[NMAX * NMAX], X[NMAX * NMAX], W[NMAX * NMAX];
    erg_real norm = R(0), tau = R(h), d;
    int n = g->n, i, j, l, s = 0, p;
    for (i = 0; i < n; ++i) {
        erg_real row = R(0);
        for (j = 0; j < n; ++j) row += RFABS(g->Afull[i * NMAX + j]);
        if (row > norm) norm = row;
    }
    while (norm * tau > R(0.5) && s < 1100) {
        tau *= R(0.5);
        ++s;
    }
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            X[i * NMAX + j] = g->Afull[i * NMAX + j] * tau;
            T[i * NMAX + j] = R(i == j ? 1 : 0);
            Phi[i * NMAX + j] = R(i == j ? 1 : 0);
        }
    for (p = 1; p <= ERG_TAYLOR; ++p) { /* T = X^p / p!; Phi += T */
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) {
                erg_real acc = R(0);
                for (l = 0; l < n; ++l) acc += T[i * NMAX + l] * X[l * NMAX + j];
                W[i * NMAX + j] = acc / R(p);
            }
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) { /* the n x n block only: the rest of the rows is never set */
                T[i * NMAX + j] = W[i * NMAX + j];
                Phi[i * NMAX + j] += W[i * NMAX + j];
            }
    }
    /* Taylor: rounding of the products and sums, and the truncation (||X|| <= 1/2: 2^-10 / 10! in the
     * float series of 9 terms, far below 2^-24 in the double one of 16) */
    d = g->dl_g0 + (ERG_SINGLE ? R(5e-10) : R(0));
    while (s-- > 0) { /* Phi <- Phi Phi */
        erg_real nrm = R(0);
        for (i = 0; i < n; ++i) {
            erg_real row = R(0);
            for (j = 0; j < n; ++j) row += RFABS(Phi[i * NMAX + j]);
            if (row > nrm) nrm = row;
        }
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) {
                erg_real c = R(0);
                for (l = 0; l < n; ++l) c += Phi[i * NMAX + l] * Phi[l * NMAX + j];
                T[i * NMAX + j] = c;
            }
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) Phi[i * NMAX + j] = T[i * NMAX + j];
        d = R(2) * nrm * d + d * d + g->dl_gk * nrm * nrm;
    }
    *err = d;
}

/* exp(A h), from the cache (ERG_DELAY_CACHE distinct h, least recently used replaced) or computed. */
static const erg_real *dl_exp(erg_governor *g, erg_real h, erg_real *err) {
    int c, pick = 0;
    ++g->dl_clock;
    for (c = 0; c < ERG_DELAY_CACHE; ++c)
        if (g->dl_key[c] == h) {
            g->dl_used[c] = g->dl_clock;
            *err = g->dl_phi_err[c];
            return g->dl_phi + c * NMAX * NMAX;
        }
    for (c = 1; c < ERG_DELAY_CACHE; ++c)
        if (g->dl_used[c] < g->dl_used[pick]) pick = c;
    expm_full(g, h, g->dl_phi + pick * NMAX * NMAX, &g->dl_phi_err[pick]);
    g->dl_key[pick] = h;
    g->dl_used[pick] = g->dl_clock;
    *err = g->dl_phi_err[pick];
    return g->dl_phi + pick * NMAX * NMAX;
}

static void dl_drop_oldest(erg_governor *g) {
    int o = g->dl_head;
    const erg_real *src = g->dl_v + 3 * o;
    erg_real b0 = src[0], b1 = src[1], b2 = src[2]; /* three scalars (a loop becomes a memmove call) */
    g->dl_span -= g->dl_h[o];
    g->dl_before[0] = b0;
    g->dl_before[1] = b1;
    g->dl_before[2] = b2;
    g->dl_head = (g->dl_head + 1) % DL_CAP;
    --g->dl_len;
}

/* DelayPredictor.push: v was in force for the last h seconds.  The entries the newer ones (with this
 * one) cover tau + h without are dropped, as in Python.  A ring still full (erg.h, "Input delay"):
 * this interval is merged into the newest entry if that holds the same v (exact); else the oldest
 * entry is dropped if the history with this one covers tau (its v becomes the reference before the
 * history: exact for every age <= tau); else (never: the step before froze v, ERG_DELAY_FULL, so the
 * references are equal) it is merged all the same. */
static void dl_push(erg_governor *g, erg_real h, const erg_real v[3]) {
    erg_real keep = g->dl_tau + h;
    int i, at;
    g->dl_span += h;
    while (g->dl_len >= 1 && g->dl_span - g->dl_h[g->dl_head] >= keep) dl_drop_oldest(g);
    if (g->dl_len == DL_CAP) {
        const erg_real *last = g->dl_v + 3 * DL_AT(g, DL_CAP - 1);
        int same = last[0] == v[0] && last[1] == v[1] && last[2] == v[2];
        if (!same && g->dl_span >= g->dl_tau) {
            dl_drop_oldest(g);
        } else {
            g->dl_h[DL_AT(g, DL_CAP - 1)] += h;
            return;
        }
    }
    at = DL_AT(g, g->dl_len);
    g->dl_h[at] = h;
    for (i = 0; i < 3; ++i) g->dl_v[3 * at + i] = v[i];
    ++g->dl_len;
}

/* DelayPredictor.value_at: the reference in force age seconds ago. */
static const erg_real *dl_value_at(const erg_governor *g, erg_real age) {
    erg_real acc = R(0);
    int i;
    for (i = g->dl_len - 1; i >= 0; --i) {
        int at = DL_AT(g, i);
        acc += g->dl_h[at];
        if (acc >= age * (R(1) - DL_SNAP)) return g->dl_v + 3 * at;
    }
    return g->dl_before;
}

/* DelayPredictor.predict: x (n) <- the model state tau ahead under the references already sent,
 * x <- x_bar(v_i) + exp(A h_i) (x - x_bar(v_i)) over the pieces of [t - tau, t), oldest first.
 * Float build: mx (n) bounds the terms of x on entry (erg.c, "Single precision") and on return
 * those of the prediction, with the rounding of each piece and of exp(A h) (first order). */
static void dl_predict(erg_governor *g, erg_real *x, erg_real *mx) {
    erg_real ph[DL_CAP + 1], need = g->dl_tau;
    const erg_real *pv[DL_CAP + 1];
    int np = 0, i, n = g->n, q, r, c;
    for (i = g->dl_len - 1; i >= 0; --i) {
        int at = DL_AT(g, i);
        erg_real h = g->dl_h[at];
        if (need <= DL_SNAP * g->dl_tau) break;
        ph[np] = h <= need * (R(1) + DL_SNAP) ? h : need;
        pv[np++] = g->dl_v + 3 * at;
        need -= ph[np - 1];
    }
    if (need > DL_SNAP * g->dl_tau) {
        ph[np] = need;
        pv[np++] = g->dl_before;
    }
    for (q = np - 1; q >= 0; --q) { /* oldest first */
        erg_real xb[NMAX], dx[NMAX], perr;
        const erg_real *v = pv[q], *Phi = dl_exp(g, ph[q], &perr);
        for (r = 0; r < n; ++r) {
            xb[r] = g->E[3 * r] * v[0] + g->E[3 * r + 1] * v[1] + g->E[3 * r + 2] * v[2] + g->e0[r];
            dx[r] = x[r] - xb[r];
        }
        for (r = 0; r < n; ++r) {
            erg_real s = R(0);
            for (c = 0; c < n; ++c) s += Phi[r * NMAX + c] * dx[c];
            x[r] = xb[r] + s;
        }
#if ERG_SINGLE
        { /* error of the piece <= |Phi^| (error of x) + rounding of x - x_bar, of the product and of the sum
           * + |I - Phi^| (error of x_bar) + ||Phi^ - Phi|| ||x - x_bar||: as terms of g(n + 16) (the de of
           * the step scales them by it), mx' = |Phi^| (mx (1 + w) + w |x_bar| + |dx|) + |I - Phi^| |x_bar|
           * + w (|x_bar| + |x'|) + err / g(n + 16) max |dx| + err max (mx + |x_bar|), w = 1 / (n + 16),
           * |x_bar| as |E||v| + |e0| */
            erg_real ev[NMAX], nm[NMAX], dmax = R(0), wmax = R(0), w = R(1) / R(n + 16);
            for (r = 0; r < n; ++r) {
                ev[r] = RFABS(g->E[3 * r]) * RFABS(v[0]) + RFABS(g->E[3 * r + 1]) * RFABS(v[1]) +
                        RFABS(g->E[3 * r + 2]) * RFABS(v[2]) + RFABS(g->e0[r]);
                if (RFABS(dx[r]) > dmax) dmax = RFABS(dx[r]);
                if (mx[r] + ev[r] > wmax) wmax = mx[r] + ev[r];
            }
            for (r = 0; r < n; ++r) {
                erg_real s = w * (ev[r] + RFABS(x[r])) + perr / g->rb_e * dmax + perr * wmax;
                for (c = 0; c < n; ++c) {
                    erg_real ph = Phi[r * NMAX + c];
                    s += RFABS(ph) * (mx[c] * (R(1) + w) + w * ev[c] + RFABS(dx[c])) + RFABS(R(r == c ? 1 : 0) - ph) * ev[c];
                }
                nm[r] = s * (R(1) + R(4) * R(U_FLOAT));
            }
            for (r = 0; r < n; ++r) mx[r] = nm[r];
        }
#else
        (void)mx;
#endif
    }
}

/* DelayPredictor.output: each channel pad_j late. */
static void dl_output(const erg_governor *g, const erg_real v[3], erg_real out[3]) {
    int j;
    for (j = 0; j < 3; ++j) out[j] = g->dl_pad[j] <= R(0) ? v[j] : dl_value_at(g, g->dl_pad[j])[j];
}

/* Products e_j e_k (j <= k) of the packed quadratic form. */
static void outer_packed(const erg_real *e, int n, erg_real *ee) {
    int r, c, p = 0;
    for (r = 0; r < n; ++r)
        for (c = r; c < n; ++c) ee[p++] = e[r] * e[c];
}

/* sum_p Pp[p] ee[p], in four partial sums (independent chains: a superscalar FPU overlaps them) */
static erg_real quad(const erg_real *Pp, const erg_real *ee, int np) {
    erg_real s0 = R(0), s1 = R(0), s2 = R(0), s3 = R(0);
    int p = 0;
    for (; p + 4 <= np; p += 4) {
        s0 += Pp[p] * ee[p];
        s1 += Pp[p + 1] * ee[p + 1];
        s2 += Pp[p + 2] * ee[p + 2];
        s3 += Pp[p + 3] * ee[p + 3];
    }
    for (; p < np; ++p) s0 += Pp[p] * ee[p];
    return (s0 + s1) + (s2 + s3);
}

/* s |s|: the signed square of Gamma (erg.margins).  Gamma <= 0 unless the equilibrium is strictly
 * inside the constraint, so a state resting at an inadmissible equilibrium (Gamma = V = 0) never
 * passes the strict test margin > 0 (the proof's side condition, docs/governor.md).  NaN stays NaN. */
static erg_real ssq(erg_real s) { return s * RFABS(s); }

/* Gamma of cylinder cy at the horizontal offset (wx, wy) of p_bar from its axis. */
static erg_real cyl_gamma(const erg_governor *g, int cy, erg_real wx, erg_real wy) {
    erg_real sx = wx * wx, sy = wy * wy, d2 = sx + sy, h = RSQRT(d2) - g->radius[cy];
    erg_real wmw = g->m00[cy] * sx + g->m11[cy] * sy + g->m01x2[cy] * (wx * wy);
    return ssq(h) * d2 / (wmw > ERG_TINY ? wmw : ERG_TINY);
}

/* Gamma of constraint i at the affine image z (walls: s; cylinders: w_x, w_y). */
static erg_real gamma_of(const erg_governor *g, int i, const erg_real *z) {
    if (i < g->mw) return ssq(z[i]) * g->inv_q[i];
    return cyl_gamma(g, i - g->mw, z[g->mw + (i - g->mw)], z[g->mw + g->mc + (i - g->mw)]);
}

static erg_status hold(erg_governor *g, erg_status status, double v[3]) {
    int i;
    if (!g->has_v) {
        status = ERG_UNINITIALISED;
        for (i = 0; i < 3; ++i) v[i] = NAN;
    } else {
        for (i = 0; i < 3; ++i) v[i] = (double)(g->has_delay && g->has_sent ? g->sent[i] : g->v[i]);
    }
    g->status = status;
    g->last_delta = R(0);
    g->step_fraction = R(0);
    return status;
}

static void dyn_pre(erg_governor *g, const double x[6], erg_real p[3]);
static void decide(erg_governor *g);
static void pbar(const erg_governor *g, const erg_real v[3], erg_real out[3]);

/* ------------------------------------------------------------------------------------------
 * erg_step, in the parts of erg.Governor's step: the input checks (valid_input, Governor.step), the
 * validated step (erg_step, Governor._advance) with the model state (step_model_state), each
 * sub-step's margins and navigation field at v (substep, step_margins, step_field), its increment
 * (step_increment) and the pacing rule (paced_step, Governor._paced_step), the bisection of a
 * trial step (bisect, trial_ok, Governor._bisect), and the outcome and diagnostics (step_finish;
 * hold above is Governor._hold).
 */

typedef struct erg_work {         /* one step's working values (on erg_step's stack) */
    erg_real xr[6];               /* the measured state x */
    erg_real p[3];                /* the requested position (after dyn_pre: the route, the retreat point) */
    erg_real v[3];                /* the reference, advanced by each accepted trial */
    erg_real v0s[3];              /* the reference acting on the plant when x was measured */
    erg_real xm[NMAX];            /* the model state the step is checked at */
    erg_real mxs[NMAX];           /* float: the terms of x_model, for the rounding bound of the trials */
    erg_real e[NMAX];             /* x_model - x_bar(v) */
    erg_real zv[2 * MMAX];        /* Gamma's affine image of v (walls, then the cylinders' x, y) */
    erg_real gam[MMAX], Vv[MMAX]; /* Gamma(v) and V(x, v) */
    erg_real rem;                 /* the time of the step not yet integrated */
    erg_real delta, fraction;     /* of the last sub-step (the diagnostics) */
    int dfull;                    /* the delay ring full and unable to drain: v frozen */
} erg_work;

typedef struct erg_dir { /* the change along a step direction rho (Governor._bisect's lr) */
    erg_real u[NMAX];      /* E rho: x_bar's */
    erg_real hr[2 * MMAX]; /* H rho: Gamma's affine image's */
#if ERG_SINGLE
    erg_real ev[NMAX], er[NMAX];         /* |E||v| + |e0| and |E||rho| */
    erg_real ms[2 * MMAX], mh[2 * MMAX]; /* |H||v| + |h0| and |H||rho| */
#endif
} erg_dir;

/* x, p_des and dt usable (Governor.step's checks): all finite, |components| < ERG_MAX_ABS, dt > 0 */
static int valid_input(const double x[6], const double p_des[3], double dt) {
    int i, ok = x && p_des && isfinite(dt) && dt > 0.0;
    for (i = 0; ok && i < 6; ++i) ok = isfinite(x[i]) && fabs(x[i]) < ERG_MAX_ABS;
    for (i = 0; ok && i < 3; ++i) ok = isfinite(p_des[i]) && fabs(p_des[i]) < ERG_MAX_ABS;
    return ok;
}

#if ERG_SINGLE
/* float: the terms of x_model, for the rounding bound of the trials */
static void model_terms(const erg_governor *g, erg_work *w) {
    int i, j;
    for (i = 0; i < g->n; ++i) {
        erg_real s = R(0);
        if (g->identity_map) {
            s = RFABS(w->xr[i]);
        } else {
            for (j = 0; j < 6; ++j) s += RFABS(g->S[i * 6 + j]) * (RFABS(w->xr[j]) + RFABS(g->offset[j]));
            if (g->has_cbv) { /* the C B v term of y: |S_v| |C B| |v| */
                for (j = 0; j < 3; ++j)
                    s += RFABS(g->S[i * 6 + 3 + j]) * (RFABS(g->CB[3 * j]) * RFABS(w->v0s[0]) +
                                                       RFABS(g->CB[3 * j + 1]) * RFABS(w->v0s[1]) +
                                                       RFABS(g->CB[3 * j + 2]) * RFABS(w->v0s[2]));
            }
            for (j = 0; j < g->k; ++j) s += RFABS(g->U[i * g->k + j]) * RFABS(g->z[j]);
        }
        w->mxs[i] = s;
    }
}
#endif

/* The model state the step is checked at (the first part of Governor._advance): v (at the first
 * step the equilibrium of the measured position), the delay line's push and the reference acting,
 * the state map with C B v and the observer (model_state), and the delay's prediction. */
static void step_model_state(erg_governor *g, erg_work *w, const double x[6], double dt) {
    erg_real y[6];
    int i;
    for (i = 0; i < 6; ++i) w->xr[i] = R(x[i]);
    if (g->has_v) {
        for (i = 0; i < 3; ++i) w->v[i] = g->v[i];
    } else {
        erg_real q[3];
        for (i = 0; i < 3; ++i) q[i] = w->xr[i] - g->g0[i];
        for (i = 0; i < 3; ++i)
            w->v[i] = g->has_ginv ? g->Ginv[3 * i] * q[0] + g->Ginv[3 * i + 1] * q[1] + g->Ginv[3 * i + 2] * q[2] : w->xr[i];
        g->has_gamma = 0;
    }
    for (i = 0; i < 6; ++i) y[i] = g->has_offset ? w->xr[i] - g->offset[i] : w->xr[i];
    for (i = 0; i < 3; ++i) w->v0s[i] = w->v[i]; /* the reference acting on the plant when x was measured */
    w->dfull = 0;
    if (g->has_delay) { /* erg.Governor._advance: v was in force since the last step; acting: sent tau ago */
        const erg_real *act;
        if (g->dl_started) {
            dl_push(g, R(dt), w->v);
        } else {
            for (i = 0; i < 3; ++i) g->dl_before[i] = w->v[i];
            g->dl_started = 1;
        }
        act = dl_value_at(g, g->dl_tau);
        for (i = 0; i < 3; ++i) w->v0s[i] = act[i];
        /* the ring full and unable to drain at the next push: freeze v so that it merges exactly */
        w->dfull = g->dl_len == ERG_MAX_DELAY_STEPS && g->dl_span < g->dl_tau;
    }
    if (g->has_cbv) /* the measured velocity less C B v, v the reference in force (erg.Governor) */
        for (i = 0; i < 3; ++i)
            y[3 + i] -= g->CB[3 * i] * w->v0s[0] + g->CB[3 * i + 1] * w->v0s[1] + g->CB[3 * i + 2] * w->v0s[2];
    if (g->identity_map) {
        for (i = 0; i < 6; ++i) w->xm[i] = w->xr[i];
    } else {
        model_state(g, y, w->v0s, dt, w->xm);
    }
#if ERG_SINGLE
    model_terms(g, w);
#endif
    if (g->has_delay) dl_predict(g, w->xm, w->mxs); /* the model state when the reference chosen now reaches the plant */
    for (i = 0; i < g->n; ++i) g->xm_last[i] = w->xm[i];
}

/* The margins Gamma - V at v: Gamma's affine image z of v and, at the first sub-step,
 * e = x_model - x_bar(v), Gamma and V.  After the first sub-step e, Gamma and V are the accepted
 * trial's: the margins are exactly the ones it checked.  Returns the smallest margin; *nan_margin
 * is set if one is NaN. */
static erg_real step_margins(const erg_governor *g, erg_work *w, int sub, int *nan_margin) {
    const erg_real *v = w->v;
    erg_real gmin = R(INFINITY);
    int i, n = g->n, m = g->m;
    if (sub == 0)
        for (i = 0; i < n; ++i)
            w->e[i] = w->xm[i] - (g->E[3 * i] * v[0] + g->E[3 * i + 1] * v[1] + g->E[3 * i + 2] * v[2] + g->e0[i]);
    for (i = 0; i < g->mw + 2 * g->mc; ++i)
        w->zv[i] = g->H[3 * i] * v[0] + g->H[3 * i + 1] * v[1] + g->H[3 * i + 2] * v[2] + g->h0[i];
    if (sub == 0) {
        erg_real ee[ERG_N_PACKED];
        int np = n * (n + 1) / 2;
        outer_packed(w->e, n, ee);
        for (i = 0; i < m; ++i) {
            w->gam[i] = g->has_gamma ? g->gamma_v[i] : gamma_of(g, i, w->zv);
            w->Vv[i] = quad(g->srcPp + g->pslot[i] * ERG_N_PACKED, ee, np);
        }
    }
    *nan_margin = 0;
    for (i = 0; i < m; ++i) {
        erg_real mg = w->gam[i] - w->Vv[i];
        if (mg != mg) *nan_margin = 1;
        else if (mg < gmin) gmin = mg;
    }
    return gmin;
}

/* The navigation field at v (erg.field): the attraction to p, the walls' and cylinders' repulsion
 * and the cylinders' circulation; rho = their sum.  Returns |p - v|. */
static erg_real step_field(const erg_governor *g, const erg_work *w, erg_real rho[3]) {
    const erg_real *v = w->v;
    erg_real fa[MMAX], d[3], ra[3], rep[3], circ[3], dist, den;
    int i, j, mw = g->mw, mc = g->mc;
    for (i = 0; i < mw; ++i) fa[i] = g->Fw[3 * i] * v[0] + g->Fw[3 * i + 1] * v[1] + g->Fw[3 * i + 2] * v[2] + g->fw0[i];
    for (i = 0; i < 3; ++i) d[i] = w->p[i] - v[i];
    dist = RSQRT(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    den = dist > g->eta ? dist : g->eta;
    for (i = 0; i < 3; ++i) {
        ra[i] = d[i] / den;
        rep[i] = R(0);
        circ[i] = R(0);
    }
    for (i = 0; i < mw; ++i)
        if (fa[i] > R(0))
            for (j = 0; j < 3; ++j) rep[j] += fa[i] * g->c_hat[3 * i + j];
    for (i = 0; i < mc; ++i) {
        erg_real zx = v[0] - g->center[2 * i], zy = v[1] - g->center[2 * i + 1];
        erg_real phi = RSQRT(zx * zx + zy * zy), zc = g->zeta_c[i];
        if (phi < zc) {
            erg_real ph = phi > R(1e-12) ? phi : R(1e-12), wt = (zc - phi) * g->inv_band, kw = wt / ph;
            rep[0] += kw * zx;
            rep[1] += kw * zy;
            if (g->circulation > R(0)) {
                erg_real nx = zx / ph, ny = zy / ph, push = -(nx * ra[0] + ny * ra[1]), c;
                erg_real tx = -ny, ty = nx, side = (tx * d[0] + ty * d[1] < R(0)) ? R(-1) : R(1);
                if (push < R(0)) push = R(0);
                c = g->circulation * wt * push * side;
                circ[0] += c * tx;
                circ[1] += c * ty;
            }
        }
    }
    for (i = 0; i < 3; ++i) rho[i] = ra[i] + rep[i] + circ[i];
    return dist;
}

/* A margin not > 0: v held, a violation if the measured position is outside a wall or cylinder */
static erg_status held_status(const erg_governor *g, const erg_real xr[6]) {
    erg_status status = ERG_HELD;
    int i;
    for (i = 0; i < g->mw; ++i)
        if (g->c_hat[3 * i] * xr[0] + g->c_hat[3 * i + 1] * xr[1] + g->c_hat[3 * i + 2] * xr[2] + g->d_hat[i] < R(0))
            status = ERG_VIOLATION;
    for (i = 0; i < g->mc; ++i) {
        erg_real dx = xr[0] - g->center[2 * i], dy = xr[1] - g->center[2 * i + 1];
        if (RSQRT(dx * dx + dy * dy) - g->radius[i] < R(0)) status = ERG_VIOLATION;
    }
    return status;
}

/* The pacing rule of erg.updates while moving cylinders are in force (Governor._paced_step).
 * p_bar closer than its band to a moving disk: evade, rho straight away from the closest one and
 * h = pace dts (*clear stays 0).  Otherwise the field's step, h at most pace dts / |G rho|, and
 * *clear = 1: the trial must keep p_bar band clear of every moving disk (pb = p_bar(v),
 * sp = G rho).  Returns h. */
static erg_real paced_step(erg_governor *g, const erg_real v[3], erg_real rho[3], erg_real h, erg_real dts, double dt,
                           erg_real pb[3], erg_real sp[3], int *clear) {
    erg_real worst = R(INFINITY);
    int i, kk = -1;
    pbar(g, v, pb);
    for (i = 0; i < g->n_mov; ++i) {
        erg_real dd = RHYPOT(pb[0] - g->mov_o[2 * i], pb[1] - g->mov_o[2 * i + 1]) - g->mov_R[i] - g->mov_band[i];
        if (dd < worst) {
            worst = dd;
            kk = i;
        }
    }
    g->evading = -1;
    if (worst < R(0)) {
        erg_real wx = pb[0] - g->mov_o[2 * kk], wy = pb[1] - g->mov_o[2 * kk + 1], nrm = RHYPOT(wx, wy);
        erg_real away[3];
        away[0] = nrm > R(0) ? wx / nrm : R(1);
        away[1] = nrm > R(0) ? wy / nrm : R(0);
        away[2] = R(0);
        for (i = 0; i < 3; ++i)
            rho[i] = g->has_ginv ? g->Ginv[3 * i] * away[0] + g->Ginv[3 * i + 1] * away[1] + g->Ginv[3 * i + 2] * away[2]
                                 : away[i];
        h = g->pace * dts;
        g->evading = g->mov_id[kk];
    } else {
        erg_real speed;
        for (i = 0; i < 3; ++i) sp[i] = g->G[3 * i] * rho[0] + g->G[3 * i + 1] * rho[1] + g->G[3 * i + 2] * rho[2];
        speed = RSQRT(sp[0] * sp[0] + sp[1] * sp[1] + sp[2] * sp[2]);
        if (speed > R(0)) {
            erg_real hp = g->pace * dts / speed;
            if (hp < h) h = hp;
        }
        *clear = 1;
    }
    for (i = 0; i < 3; ++i) sp[i] = g->G[3 * i] * rho[0] + g->G[3 * i + 1] * rho[1] + g->G[3 * i + 2] * rho[2];
    if (dt > g->moving_dt_max) g->dt_over = 1;
    return h;
}

/* The change along rho of what a trial v + t rho checks (and, float, of the terms of its bounds) */
static void step_direction(const erg_governor *g, const erg_real v[3], const erg_real rho[3], erg_dir *dr) {
    int i, n = g->n, nz = g->mw + 2 * g->mc;
    for (i = 0; i < n; ++i) dr->u[i] = g->E[3 * i] * rho[0] + g->E[3 * i + 1] * rho[1] + g->E[3 * i + 2] * rho[2];
    for (i = 0; i < nz; ++i) dr->hr[i] = g->H[3 * i] * rho[0] + g->H[3 * i + 1] * rho[1] + g->H[3 * i + 2] * rho[2];
#if ERG_SINGLE
    for (i = 0; i < n; ++i) {
        dr->ev[i] = RFABS(g->E[3 * i]) * RFABS(v[0]) + RFABS(g->E[3 * i + 1]) * RFABS(v[1]) +
                    RFABS(g->E[3 * i + 2]) * RFABS(v[2]) + RFABS(g->e0[i]);
        dr->er[i] = RFABS(g->E[3 * i]) * RFABS(rho[0]) + RFABS(g->E[3 * i + 1]) * RFABS(rho[1]) +
                    RFABS(g->E[3 * i + 2]) * RFABS(rho[2]);
    }
    for (i = 0; i < nz; ++i) {
        dr->ms[i] = RFABS(g->H[3 * i]) * RFABS(v[0]) + RFABS(g->H[3 * i + 1]) * RFABS(v[1]) +
                    RFABS(g->H[3 * i + 2]) * RFABS(v[2]) + RFABS(g->h0[i]);
        dr->mh[i] = RFABS(g->H[3 * i]) * RFABS(rho[0]) + RFABS(g->H[3 * i + 1]) * RFABS(rho[1]) +
                    RFABS(g->H[3 * i + 2]) * RFABS(rho[2]);
    }
#else
    (void)v;
#endif
}

#if ERG_SINGLE
/* float: the bound eps on the rounding of the trial's margin Gamma - V of constraint i (gc, Vc),
 * derived in the file's header; enorm = ||e^||, de its componentwise error */
static erg_real trial_eps(const erg_governor *g, const erg_real *zv, const erg_dir *dr, int i, erg_real t, erg_real gc,
                          erg_real Vc, erg_real enorm, erg_real de) {
    int mw = g->mw, mc = g->mc;
    erg_real sg = g->p_abs[i], eg, ev2;
    ev2 = g->rb_v * sg * enorm * enorm + sg * (R(2) * enorm * de + de * de);
    if (i < mw) {
        erg_real s = zv[i] + t * dr->hr[i];
        erg_real a = s > R(0) ? s : R(0);
        erg_real ds = g->rb_16 * (dr->ms[i] + t * dr->mh[i] + RFABS(s));
        eg = g->inv_q[i] * (R(1) + g->rb_4) * (g->rb_4 * a * a + (R(2) * a + ds) * ds);
    } else {
        int cy = i - mw, rx = mw + cy, ry = mw + mc + cy;
        erg_real wx = zv[rx] + t * dr->hr[rx], wy = zv[ry] + t * dr->hr[ry];
        erg_real d2 = wx * wx + wy * wy, nw = RSQRT(d2), a = nw - g->radius[cy];
        eg = R(0);
        if (gc > R(0)) {
            erg_real wmw = g->m00[cy] * (wx * wx) + g->m11[cy] * (wy * wy) + g->m01x2[cy] * (wx * wy);
            erg_real dw = g->rb_16 * (dr->ms[rx] + t * dr->mh[rx] + RFABS(wx) + dr->ms[ry] + t * dr->mh[ry] + RFABS(wy));
            erg_real dh = g->rb_3 * (nw + g->radius[cy]) + dw, ph = g->cyl_phi[cy];
            if (a < R(0)) a = R(0);
            eg = (wmw > ERG_TINY && ph < R(0.25)) ? d2 / wmw / (R(1) - ph) * ((ph + g->rb_4) * a * a + (R(2) * a + dh) * dh)
                                                   : R(INFINITY);
        }
    }
    return R(2) * (eg + ev2 + R(U_FLOAT) * (RFABS(gc) + RFABS(Vc)));
}
#endif

/* A trial v + t rho: its e (ec), Gamma (gc) and V (Vc), and whether every margin is > 0 (float:
 * and beats its rounding bound eps), checked up to the first that is not */
static int trial_ok(const erg_governor *g, const erg_work *w, const erg_dir *dr, erg_real t, erg_real *ec, erg_real *gc,
                    erg_real *Vc, erg_real *eps) {
    erg_real ee[ERG_N_PACKED];
    int i, n = g->n, mw = g->mw, mc = g->mc, np = n * (n + 1) / 2, pass = 1;
#if ERG_SINGLE
    erg_real enorm = R(0), de = R(0);
#endif
    for (i = 0; i < n; ++i) ec[i] = w->e[i] - t * dr->u[i];
#if ERG_SINGLE
    for (i = 0; i < n; ++i) {
        erg_real a = RFABS(ec[i]), b = g->rb_e * (w->mxs[i] + R(2) * (dr->ev[i] + t * dr->er[i]) + a);
        if (a > enorm) enorm = a;
        if (b > de) de = b;
    }
#else
    (void)eps;
#endif
    outer_packed(ec, n, ee);
    for (i = 0; i < g->m && pass; ++i) {
        if (i < mw) {
            erg_real s = w->zv[i] + t * dr->hr[i];
            gc[i] = ssq(s) * g->inv_q[i];
        } else {
            int cy = i - mw;
            gc[i] = cyl_gamma(g, cy, w->zv[mw + cy] + t * dr->hr[mw + cy], w->zv[mw + mc + cy] + t * dr->hr[mw + mc + cy]);
        }
        Vc[i] = quad(g->srcPp + g->pslot[i] * ERG_N_PACKED, ee, np);
#if ERG_SINGLE
        eps[i] = trial_eps(g, w->zv, dr, i, t, gc[i], Vc[i], enorm, de);
        if (!(gc[i] - Vc[i] >= eps[i] && gc[i] - Vc[i] > R(0))) pass = 0;
#else
        if (!(gc[i] - Vc[i] > R(0))) pass = 0;
#endif
    }
    return pass;
}

/* The pacing rule's check of a field step's trial: p_bar + t G rho band clear of every moving disk */
static int clear_of_moving(const erg_governor *g, const erg_real pb[3], const erg_real sp[3], erg_real t) {
    int i;
    for (i = 0; i < g->n_mov; ++i) {
        erg_real px = pb[0] + t * sp[0], py = pb[1] + t * sp[1];
        erg_real ox = g->mov_o[2 * i], oy = g->mov_o[2 * i + 1];
#if ERG_SINGLE /* float: the clearance must beat a bound on its rounding */
        erg_real tol = R(16) * R(U_FLOAT) * (RFABS(px) + RFABS(py) + RFABS(ox) + RFABS(oy) + g->mov_R[i] + g->mov_band[i]);
#else
        erg_real tol = R(0);
#endif
        if (!(RHYPOT(px - ox, py - oy) - g->mov_R[i] >= g->mov_band[i] + tol)) return 0;
    }
    return 1;
}

/* The trials v + t rho, t = h, h/2, ... (Governor._bisect; at most max_bisections halvings): the first
 * that trial_ok passes (and, pb given, that keeps p_bar clear of the moving disks) becomes v, with its
 * e, Gamma and V (float: and eps).  Returns its fraction t / h; 0 if none passed. */
static erg_real bisect(erg_governor *g, erg_work *w, const erg_real rho[3], erg_real h, const erg_real *pb,
                       const erg_real *sp) {
    erg_dir dr;
    erg_real ec[NMAX], gc[MMAX], Vc[MMAX], frac = R(1);
    int it, i;
#if ERG_SINGLE
    erg_real eps[MMAX];
#else
    erg_real *eps = 0; /* double: no rounding bound */
#endif
    step_direction(g, w->v, rho, &dr);
    for (it = 0; it <= g->max_bisections; ++it) {
        erg_real t = h * frac;
        if (trial_ok(g, w, &dr, t, ec, gc, Vc, eps) && (!pb || clear_of_moving(g, pb, sp, t))) {
            for (i = 0; i < 3; ++i) w->v[i] = w->v[i] + t * rho[i];
            for (i = 0; i < g->n; ++i) w->e[i] = ec[i];
            for (i = 0; i < g->m; ++i) {
                w->gam[i] = gc[i];
                w->Vv[i] = Vc[i];
#if ERG_SINGLE
                g->eps[i] = eps[i];
#endif
            }
            return frac;
        }
        frac *= R(0.5);
    }
    return R(0);
}

/* A sub-step whose margins are all > 0: Delta = kappa min margin and the increment h = dt Delta,
 * at most hmax = (zeta - delta) / 2 (the rest of dt is left to the next sub-step) and at most
 * max(|p - v|, eta); paced while moving cylinders are in force, then bisected. */
static void step_increment(erg_governor *g, erg_work *w, erg_real gmin, erg_real dist, erg_real rho[3], double dt) {
    erg_real h, dts, hmax = R(0.5) * (g->zeta - g->delta), cap = dist > g->eta ? dist : g->eta;
    erg_real pb[3] = {R(0), R(0), R(0)}, sp[3] = {R(0), R(0), R(0)};
    int clear = 0; /* pacing rule, field step: the trial must keep p_bar band clear of every moving disk */
    w->delta = g->kappa * gmin;
    h = w->rem * w->delta;
    dts = w->rem;
    if (h > hmax && w->delta < R(INFINITY)) { /* Delta = inf: no constraint, no repulsion to bound */
        h = hmax;
        dts = hmax / w->delta;
    }
    w->rem -= dts;
    if (cap < h) h = cap;
    if (g->n_mov > 0) h = paced_step(g, w->v, rho, h, dts, dt, pb, sp, &clear);
    if (h > R(0)) w->fraction = bisect(g, w, rho, h, clear ? pb : 0, sp);
    if (g->n_mov > 0 && g->evading >= 0 && !(w->fraction > R(0))) g->evade_blocked = 1;
}

/* One sub-step at v (the body of Governor._advance's loop): the margins and the field at v, then an
 * error (a NaN margin), held or violation, frozen (the delay ring full), or a step */
static erg_status substep(erg_governor *g, erg_work *w, int sub, double dt) {
    erg_real rho[3], gmin, dist;
    int nan_margin;
    gmin = step_margins(g, w, sub, &nan_margin);
    dist = step_field(g, w, rho);
    w->delta = R(0);
    w->fraction = R(0);
    if (nan_margin) return ERG_ERROR;
    if (!(gmin > R(0))) return held_status(g, w->xr); /* strict: a margin of 0 (e.g. Gamma = V = 0) is not satisfied */
    if (w->dfull) return ERG_DELAY_FULL;              /* erg.h, "Input delay": v frozen (the margins are those of v) */
    step_increment(g, w, gmin, dist, rho, dt);
    return ERG_OK;
}

/* The outcome (the end of Governor._advance): v and what the plant is sent, the margins at v and
 * the diagnostics; then the cells' and the pending update's decision on what the state satisfies */
static erg_status step_finish(erg_governor *g, const erg_work *w, erg_status status, double v_out[3]) {
    int i;
    for (i = 0; i < 3; ++i) {
        g->v[i] = w->v[i];
        if (g->k) g->v_prev[i] = g->has_delay ? w->v0s[i] : w->v[i]; /* the plant's input until the next step */
        v_out[i] = (double)w->v[i];
    }
    if (g->has_delay) { /* each channel pad_j late (DelayPredictor.output) */
        dl_output(g, w->v, g->sent);
        g->has_sent = 1;
        for (i = 0; i < 3; ++i) v_out[i] = (double)g->sent[i];
    }
    g->has_v = 1;
    for (i = 0; i < g->m; ++i) {
        g->gamma_v[i] = w->gam[i];
        g->gamma[i] = w->gam[i];
        g->V[i] = w->Vv[i];
    }
    g->has_gamma = 1;
    g->status = status;
    g->last_delta = w->delta;
    g->step_fraction = w->fraction;
    if (g->dyn && (g->has_target || g->target_cell >= 0)) decide(g); /* apply what the state satisfies */
    return status;
}

/* Governor.step and _advance: the input checks (valid_input; hold, Governor._hold, if they fail),
 * the model state, then the sub-steps (erg.Governor, "Long steps"): each Euler increment
 * h = dt Delta is at most hmax = (zeta - delta) / 2; a longer step goes on from the new v, checked
 * at the same measured state, until dt is used up or ERG_SUBSTEPS_MAX sub-steps are done.  One
 * function for both: gcc -O2 inlines the static parts (called once) into it, not a separate
 * _advance, and tests/erg/test_c_arm.py checks erg_step's body for double arithmetic (float). */
erg_status erg_step(erg_governor *g, const double x[6], const double p_des[3], double dt, double v_out[3]) {
    erg_work w;
    erg_status status = ERG_OK;
    int i, sub;
    if (!g || !v_out) return ERG_ERROR;
    if (g->magic != ERG_MAGIC) {
        for (i = 0; i < 3; ++i) v_out[i] = NAN;
        return ERG_ERROR;
    }
    g->dt_over = 0; /* per-step notes of the pacing rule (as the reason of erg.Governor's diagnostics) */
    g->evading = -1; /* set only by a step that evades (erg.Governor.step resets it the same way) */
    g->evade_blocked = 0;
    if (!valid_input(x, p_des, dt)) return hold(g, ERG_INVALID_INPUT, v_out);
    for (i = 0; i < 3; ++i) w.p[i] = R(p_des[i]);
    if (g->dyn) dyn_pre(g, x, w.p); /* cells: route; pending update: retreat point */
    w.rem = R(dt);
    w.delta = R(0);
    w.fraction = R(0);
    step_model_state(g, &w, x, dt);
    for (sub = 0; sub < ERG_SUBSTEPS_MAX; ++sub) {
        status = substep(g, &w, sub, dt);
        if (status != ERG_OK || !(w.fraction > R(0)) || !(w.rem > R(0))) break; /* held, stuck, or dt used up */
    }
    return step_finish(g, &w, status, v_out);
}

/* ------------------------------------------------------------------------------------------
 * Geofences that change in flight and cells: the C twin of erg.updates.DynamicGeofence and
 * erg.cells (see docs/governor.md).  Everything here runs in erg_real (it is called from
 * erg_step); erg_update_geofence parses its double input first.
 * ------------------------------------------------------------------------------------------ */

#define RETREAT_EXTRA R(0.05)
#define PROJECT_ITERATIONS 100

typedef struct erg_oc { /* an offset constraint of project(): wall (a = c_hat, b = d_hat) or cylinder (a = centre, b = radius) */
    erg_real a[3], b, off;
} erg_oc;

static int slot_of(int src) { return src >= 0 ? src : MMAX + (-1 - src); }

static void pbar(const erg_governor *g, const erg_real v[3], erg_real out[3]) {
    int r;
    for (r = 0; r < 3; ++r) out[r] = g->G[3 * r] * v[0] + g->G[3 * r + 1] * v[1] + g->G[3 * r + 2] * v[2] + g->g0[r];
}

/* The reference whose equilibrium position is q (itself when that map is singular). */
static void reference(const erg_governor *g, const erg_real q[3], erg_real out[3]) {
    erg_real d[3];
    int i;
    for (i = 0; i < 3; ++i) d[i] = q[i] - g->g0[i];
    for (i = 0; i < 3; ++i)
        out[i] = g->has_ginv ? g->Ginv[3 * i] * d[0] + g->Ginv[3 * i + 1] * d[1] + g->Ginv[3 * i + 2] * d[2] : q[i];
}

static void oc_of(const erg_con *k, erg_real off, erg_oc *o) {
    if (k->kind == 0) {
        o->a[0] = k->ch[0];
        o->a[1] = k->ch[1];
        o->a[2] = k->ch[2];
        o->b = k->dh;
    } else {
        o->a[0] = k->cen[0];
        o->a[1] = k->cen[1];
        o->a[2] = R(0);
        o->b = k->rg;
    }
    o->off = off;
}

/* erg.cells.project: cyclic projections, walls then cylinders, at most 100 passes; done when a
 * pass moves nothing or leaves q exactly where the pass before left it (a fixed point of
 * conflicting constraints: every further pass would return it again). */
static void project(erg_real q[3], const erg_oc *w, int nw, const erg_oc *c, int nc) {
    int it, i;
    for (it = 0; it < PROJECT_ITERATIONS; ++it) {
        erg_real before[3];
        int moved = 0;
        before[0] = q[0];
        before[1] = q[1];
        before[2] = q[2];
        for (i = 0; i < nw; ++i) {
            erg_real s = w[i].a[0] * q[0] + w[i].a[1] * q[1] + w[i].a[2] * q[2] + w[i].b;
            if (s < w[i].off - R(1e-12)) {
                erg_real t = w[i].off - s;
                q[0] += t * w[i].a[0];
                q[1] += t * w[i].a[1];
                q[2] += t * w[i].a[2];
                moved = 1;
            }
        }
        for (i = 0; i < nc; ++i) {
            erg_real dx = q[0] - c[i].a[0], dy = q[1] - c[i].a[1], dist = RSQRT(dx * dx + dy * dy);
            erg_real need = c[i].b + c[i].off;
            if (dist < need - R(1e-12)) {
                erg_real ux = R(1), uy = R(0);
                if (dist > R(0)) {
                    ux = dx / dist;
                    uy = dy / dist;
                }
                q[0] = c[i].a[0] + need * ux;
                q[1] = c[i].a[1] + need * uy;
                moved = 1;
            }
        }
        if (!moved || (q[0] == before[0] && q[1] == before[1] && q[2] == before[2])) break;
    }
}

static int satisfies(const erg_real q[3], const erg_oc *w, int nw, const erg_oc *c, int nc) {
    int i;
    for (i = 0; i < nw; ++i)
        if (w[i].a[0] * q[0] + w[i].a[1] * q[1] + w[i].a[2] * q[2] + w[i].b < w[i].off - R(1e-6)) return 0;
    for (i = 0; i < nc; ++i) {
        erg_real dx = q[0] - c[i].a[0], dy = q[1] - c[i].a[1];
        if (RSQRT(dx * dx + dy * dy) < c[i].b + c[i].off - R(1e-6)) return 0;
    }
    return 1;
}

static int same_geometry(const erg_con *a, const erg_con *b) {
    if (a->kind != b->kind) return 0;
    if (a->kind == 0) return a->c[0] == b->c[0] && a->c[1] == b->c[1] && a->c[2] == b->c[2] && a->d == b->d;
    return a->center[0] == b->center[0] && a->center[1] == b->center[1] && a->rgd == b->rgd;
}

static const erg_con *cell_wall(const erg_governor *g, int cell, int j) {
    return &g->cell_walls[cell * ERG_MAX_CELL_WALLS + j];
}

/* list = fence (or the pending update) + the walls of a cell (-1: none); returns the count */
static int con_list(const erg_governor *g, const erg_con *fence, int nf, int cell, const erg_con **out) {
    int i, n = 0;
    for (i = 0; i < nf; ++i) out[n++] = &fence[i];
    if (cell >= 0)
        for (i = 0; i < g->cell_nw[cell]; ++i) out[n++] = cell_wall(g, cell, i);
    return n;
}

/* Put the constraints in force (fence + the current cell's walls) into the step's tables. */
static void rebuild(erg_governor *g) {
    const erg_con *list[MMAX], *cyl[MMAX];
    int n = con_list(g, FENCE(g), g->n_fence, g->cell, list), i, j, mw = 0, mc = 0, pass;
    for (pass = 0; pass < 2; ++pass)
        for (i = 0; i < n; ++i) {
            const erg_con *k = list[i];
            int sl = slot_of(k->src), idx;
            const erg_real *M = g->srcM + 9 * sl;
            if (k->kind != pass) continue;
            idx = pass == 0 ? mw : -1;
            if (pass == 0) {
                g->inv_q[idx] = k->tinvq;
                for (j = 0; j < 3; ++j) {
                    g->c_hat[3 * idx + j] = k->ch[j];
                    g->H[3 * idx + j] = k->tH[j];
                    g->Fw[3 * idx + j] = -k->ch[j] * g->inv_band;
                }
                g->d_hat[idx] = k->dh;
                g->h0[idx] = k->th0[0];
                g->fw0[idx] = (g->zeta - k->dh) * g->inv_band;
                ++mw;
            } else {
                idx = mw + mc;
                g->center[2 * mc] = k->cen[0];
                g->center[2 * mc + 1] = k->cen[1];
                g->radius[mc] = k->rg;
                g->zeta_c[mc] = g->zeta + k->rg;
                g->m00[mc] = M[0];
                g->m11[mc] = M[4];
                g->m01x2[mc] = R(2) * M[1];
                g->cyl_phi[mc] = g->src_phi[sl];
                cyl[mc] = k;
                ++mc;
            }
            g->pslot[idx] = sl;
            g->p_abs[idx] = g->src_pabs[sl];
        }
    for (i = 0; i < mc; ++i) { /* cylinder rows of the affine map, after the walls */
        int rx = mw + i, ry = mw + mc + i;
        for (j = 0; j < 3; ++j) {
            g->H[3 * rx + j] = g->G[j];
            g->H[3 * ry + j] = g->G[3 + j];
        }
        g->h0[rx] = cyl[i]->th0[0];
        g->h0[ry] = cyl[i]->th0[1];
    }
    g->mw = mw;
    g->mc = mc;
    g->m = mw + mc;
    g->has_gamma = 0;
}

/* Index (in list) of the first constraint the last step's state does not satisfy
 * (Gamma_i(v) - V_i(x, v) > 0, NaN fails), or -1 when it satisfies all. */
static int first_unsatisfied(const erg_governor *g, const erg_con *const *list, int n) {
    erg_real pb[3], e[NMAX], ee[ERG_N_PACKED];
    int i, nn = g->n, np = g->n * (g->n + 1) / 2;
    pbar(g, g->v, pb);
    for (i = 0; i < nn; ++i)
        e[i] = g->xm_last[i] - (g->E[3 * i] * g->v[0] + g->E[3 * i + 1] * g->v[1] + g->E[3 * i + 2] * g->v[2] + g->e0[i]);
    outer_packed(e, nn, ee);
    for (i = 0; i < n; ++i) {
        const erg_con *k = list[i];
        int sl = slot_of(k->src);
        const erg_real *M = g->srcM + 9 * sl;
        erg_real gam, V, thr = R(0);
        if (k->kind == 0) {
            erg_real q = R(0), s = k->ch[0] * pb[0] + k->ch[1] * pb[1] + k->ch[2] * pb[2] + k->dh;
            int r, c;
            for (r = 0; r < 3; ++r)
                for (c = 0; c < 3; ++c) q += k->ch[r] * M[r * 3 + c] * k->ch[c];
            gam = ssq(s) / q;
        } else {
            erg_real wx = pb[0] - k->cen[0], wy = pb[1] - k->cen[1], sx = wx * wx, sy = wy * wy, d2 = sx + sy;
            erg_real h = RSQRT(d2) - k->rg;
            erg_real wmw = M[0] * sx + M[4] * sy + R(2) * M[1] * (wx * wy);
            gam = ssq(h) * d2 / (wmw > ERG_TINY ? wmw : ERG_TINY);
        }
        V = quad(g->srcPp + sl * ERG_N_PACKED, ee, np);
#if ERG_SINGLE
        thr = R(64) * R(U_FLOAT) * (RFABS(gam) + RFABS(V)); /* float: a switch needs a margin above rounding */
#endif
        if (!(gam - V >= thr && gam - V > R(0))) return i; /* strictly, as erg.updates */
    }
    return -1;
}

/* erg.updates.DynamicGeofence._decide: apply each target (update, next cell) the state satisfies. */
static void decide(erg_governor *g) {
    const erg_con *list[MMAX];
    int n, bad;
    if (!g->has_v || g->status == ERG_UNINITIALISED) {
        if (g->has_target) {
            g->update_status = ERG_UPDATE_PENDING;
            g->update_reason = ERG_R_NO_STATE;
            g->update_index = -1;
        }
        return;
    }
    if (g->has_target) {
        n = con_list(g, TARGET(g), g->n_target, g->cell, list);
        bad = first_unsatisfied(g, list, n);
        if (bad < 0) {
            g->fi = 1 - g->fi; /* the target becomes the fence (two buffers: no copy) */
            g->n_fence = g->n_target;
            g->has_target = 0;
            g->update_status = ERG_UPDATE_OK;
            g->update_reason = ERG_R_NONE;
            g->update_index = -1;
            rebuild(g);
        } else {
            g->update_status = ERG_UPDATE_PENDING;
            g->update_reason = ERG_R_NOT_SATISFIED;
            g->update_index = bad;
        }
    }
    if (g->target_cell >= 0) {
        n = con_list(g, FENCE(g), g->n_fence, g->target_cell, list);
        if (first_unsatisfied(g, list, n) < 0) {
            g->cell = g->target_cell;
            g->target_cell = -1;
            g->switches += 1;
            rebuild(g);
        }
    }
}

/* erg.cells.cell_of: the current cell if it contains p, else the first containing cell, else the
 * one p violates least (*inside = 0). */
static int cell_of(const erg_governor *g, const erg_real p[3], int current, int *inside) {
    int k, j, best = 0;
    erg_real best_m = R(0);
    for (k = (current >= 0 ? -1 : 0); k < g->n_cells; ++k) {
        int c = k < 0 ? current : k;
        erg_real mg = R(INFINITY);
        for (j = 0; j < g->cell_nw[c]; ++j) {
            const erg_con *w = cell_wall(g, c, j);
            erg_real s = w->ch[0] * p[0] + w->ch[1] * p[1] + w->ch[2] * p[2] + w->dh;
            if (s < mg) mg = s;
        }
        if (k < 0) {
            if (mg >= R(0)) {
                *inside = 1;
                return current;
            }
            continue;
        }
        if (k == 0 || mg > best_m) {
            best = k;
            best_m = mg;
        }
    }
    *inside = best_m >= R(0);
    return best;
}

static erg_real dist3(const erg_real *a, const erg_real *b) {
    erg_real d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return RSQRT(d0 * d0 + d1 * d1 + d2 * d2);
}

static int shares_cell(const erg_governor *g, int i, int j) {
    const int *a = g->ov_cells + 2 * i, *b = g->ov_cells + 2 * j;
    return a[0] == b[0] || a[0] == b[1] || a[1] == b[0] || a[1] == b[1];
}

/* erg.cells.route: the overlap to cross first on the shortest path (Dijkstra over portals), or -1. */
static int route(const erg_governor *g, int start, int goal, const erg_real p_from[3], const erg_real p_to[3]) {
    erg_real dist[ERG_MAX_OVERLAPS], best = R(INFINITY);
    int first[ERG_MAX_OVERLAPS], done[ERG_MAX_OVERLAPS], k = g->n_ov, i, j, best_first = -1;
    if (start == goal) return -1;
    for (i = 0; i < k; ++i) {
        dist[i] = R(INFINITY);
        first[i] = -1;
        done[i] = 0;
        if (g->ov_cells[2 * i] == start || g->ov_cells[2 * i + 1] == start) {
            dist[i] = dist3(g->ov_portal + 3 * i, p_from);
            first[i] = i;
        }
    }
    for (;;) {
        int pick = -1;
        for (j = 0; j < k; ++j)
            if (!done[j] && (pick < 0 || dist[j] < dist[pick])) pick = j;
        if (pick < 0 || !(dist[pick] < R(INFINITY))) break;
        done[pick] = 1;
        if (g->ov_cells[2 * pick] == goal || g->ov_cells[2 * pick + 1] == goal) {
            erg_real total = dist[pick] + dist3(p_to, g->ov_portal + 3 * pick);
            if (total < best) {
                best = total;
                best_first = first[pick];
            }
        }
        for (j = 0; j < k; ++j) {
            erg_real alt;
            if (done[j] || !shares_cell(g, pick, j)) continue;
            alt = dist[pick] + dist3(g->ov_portal + 3 * j, g->ov_portal + 3 * pick);
            if (alt < dist[j]) {
                dist[j] = alt;
                first[j] = first[pick];
            }
        }
    }
    return best_first;
}

/* erg.updates.DynamicGeofence._route: the next cell towards p and the reference to steer to. */
static void route_step(erg_governor *g, erg_real p[3]) {
    erg_real pf[3], q[3];
    erg_oc w[2 * ERG_MAX_CELL_WALLS];
    int goal, k, nxt, i, nw = 0;
    if (g->route_valid && g->route_cell == g->cell && g->route_key[0] == p[0] && g->route_key[1] == p[1] &&
        g->route_key[2] == p[2]) {
        goal = g->route_goal;
        k = g->route_k;
        for (i = 0; i < 3; ++i) p[i] = g->route_pdes[i];
    } else {
        erg_real goal_p[3];
        int inside;
        for (i = 0; i < 3; ++i) g->route_key[i] = p[i];
        pbar(g, p, goal_p);
        goal = cell_of(g, goal_p, g->cell, &inside);
        if (!inside) {
            for (i = 0; i < g->cell_nw[goal]; ++i) oc_of(cell_wall(g, goal, i), R(0), &w[i]);
            project(goal_p, w, g->cell_nw[goal], 0, 0);
            reference(g, goal_p, p);
        }
        k = -1;
        if (goal != g->cell) {
            if (g->has_v) pbar(g, g->v, pf);
            else for (i = 0; i < 3; ++i) pf[i] = goal_p[i];
            k = route(g, g->cell, goal, pf, goal_p);
        }
        g->route_valid = 1;
        g->route_cell = g->cell;
        g->route_goal = goal;
        g->route_k = k;
        for (i = 0; i < 3; ++i) g->route_pdes[i] = p[i];
    }
    if (goal == g->cell || k < 0) {
        g->target_cell = -1;
        return;
    }
    if (g->has_v) pbar(g, g->v, pf);
    else pbar(g, p, pf);
    nxt = g->ov_cells[2 * k] == g->cell ? g->ov_cells[2 * k + 1] : g->ov_cells[2 * k];
    g->target_cell = nxt;
    {
        erg_real inset = g->delta + RETREAT_EXTRA, half = R(0.5) * g->ov_clear[k];
        if (half < inset) inset = half;
        for (i = 0; i < g->cell_nw[g->cell]; ++i) oc_of(cell_wall(g, g->cell, i), inset, &w[nw++]);
        for (i = 0; i < g->cell_nw[nxt]; ++i) oc_of(cell_wall(g, nxt, i), inset, &w[nw++]);
    }
    for (i = 0; i < 3; ++i) q[i] = pf[i];
    project(q, w, nw, 0, 0);
    reference(g, q, p);
}

/* erg.updates.DynamicGeofence._retreat_point: v moved clear of the pending constraints. */
static void retreat(erg_governor *g, erg_real p[3]) {
    static const erg_real scales[4] = {R(1), R(0.5), R(0.25), R(0)};
    const erg_con *now[MMAX], *tgt[MMAX], *pend[MMAX];
    erg_oc w[2 * MMAX], c[2 * MMAX];
    erg_real start[3], q[3];
    int n_now, n_tgt, n_pend = 0, i, j, s;
    if (!g->has_v) return;
    n_now = con_list(g, FENCE(g), g->n_fence, g->cell, now);
    n_tgt = con_list(g, g->has_target ? TARGET(g) : FENCE(g), g->has_target ? g->n_target : g->n_fence,
                     g->target_cell >= 0 ? g->target_cell : g->cell, tgt);
    for (i = 0; i < n_tgt; ++i) {
        int known = 0;
        for (j = 0; j < n_now && !known; ++j) known = same_geometry(tgt[i], now[j]);
        if (!known) pend[n_pend++] = tgt[i];
    }
    pbar(g, g->v, start);
    for (s = 0; s < 4; ++s) {
        erg_real off_p = scales[s] * (g->delta + RETREAT_EXTRA), off_n = scales[s] * g->delta;
        int nw = 0, nc = 0;
        for (i = 0; i < n_pend; ++i)
            if (pend[i]->kind == 0) oc_of(pend[i], off_p, &w[nw++]);
        for (i = 0; i < n_now; ++i)
            if (now[i]->kind == 0) oc_of(now[i], off_n, &w[nw++]);
        for (i = 0; i < n_pend; ++i)
            if (pend[i]->kind == 1) oc_of(pend[i], off_p, &c[nc++]);
        for (i = 0; i < n_now; ++i)
            if (now[i]->kind == 1) oc_of(now[i], off_n, &c[nc++]);
        for (i = 0; i < 3; ++i) q[i] = start[i];
        project(q, w, nw, c, nc);
        if (satisfies(q, w, nw, c, nc)) {
            reference(g, q, p);
            return;
        }
    }
    for (i = 0; i < 3; ++i) p[i] = g->v[i];
}

/* Before the step (erg.updates.DynamicGeofence.step): the first cell, the route, the retreat point. */
static void dyn_pre(erg_governor *g, const double x[6], erg_real p[3]) {
    if (g->n_cells && g->cell < 0) {
        erg_real ref[3];
        int inside, i;
        if (g->has_v) pbar(g, g->v, ref);
        else for (i = 0; i < 3; ++i) ref[i] = R(x[i]);
        g->cell = cell_of(g, ref, -1, &inside);
        rebuild(g);
    }
    if (g->n_cells) route_step(g, p);
    if (g->has_target) retreat(g, p);
}

static int family_for(const erg_governor *g, int kind, const double *c) {
    int f;
    for (f = 0; f < g->n_fam; ++f) {
        int fk = g->fam_kind[f];
        if (kind == 1 && fk == ERG_FAMILY_CYLINDER) return f;
        if (kind == 0 && fk == ERG_FAMILY_WALL_ANY) return f;
        if (kind == 0 && fk == ERG_FAMILY_WALL_HORIZONTAL &&
            fabs(c[2]) <= 1e-12 * sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]))
            return f;
    }
    return -1;
}

int erg_init_full(erg_governor *g, const erg_bundle *b, const erg_geometry *geo, const erg_options *opt) {
    int rc = erg_init_options(g, b, opt), f, k, j, off = 0;
    if (rc || !geo) return rc;
    g->magic = 0;
    if (geo->abi != ERG_GEOMETRY_ABI) return ERG_E_ABI;
    if (geo->n_families < 0 || geo->n_families > ERG_MAX_FAMILIES || geo->n_cells < 0 || geo->n_cells > ERG_MAX_CELLS ||
        geo->n_overlaps < 0 || geo->n_overlaps > ERG_MAX_OVERLAPS)
        return ERG_E_SIZE;
    if ((geo->n_families && (!geo->family_kind || !geo->family_P)) ||
        (geo->n_cells && (!geo->cell_n_walls || !geo->cell_wall_c || !geo->cell_wall_d)) ||
        (geo->n_overlaps && (!geo->overlap_cells || !geo->overlap_portal || !geo->overlap_clearance)))
        return ERG_E_NULL;
    g->n_fam = geo->n_families;
    for (f = 0; f < g->n_fam; ++f) {
        int kind = geo->family_kind[f], e;
        if (kind < 0 || kind > 2) return ERG_E_GEOMETRY;
        for (e = 0; e < f; ++e)
            if (g->fam_kind[e] == kind) return ERG_E_GEOMETRY;
        g->fam_kind[f] = kind;
        if (load_source(g, MMAX + f, geo->family_P + (long)f * b->n_states * b->n_states, b)) return ERG_E_CERTIFICATE;
    }
    g->n_cells = geo->n_cells;
    for (k = 0; k < g->n_cells; ++k) {
        int nw = geo->cell_n_walls[k];
        if (nw < 1 || nw > ERG_MAX_CELL_WALLS || g->m0 + nw > MMAX) return ERG_E_SIZE;
        g->cell_nw[k] = nw;
        for (j = 0; j < nw; ++j, ++off) {
            const double *c = geo->cell_wall_c + 3 * off;
            int fam;
            if (!finite_all(c, 3) || !isfinite(geo->cell_wall_d[off])) return ERG_E_NONFINITE;
            if (!(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] > 0.0)) return ERG_E_GEOFENCE;
            fam = family_for(g, 0, c);
            if (fam < 0) return ERG_E_GEOMETRY;
            fence_con(&g->cell_walls[k * ERG_MAX_CELL_WALLS + j], 0, -1 - fam, c, geo->cell_wall_d[off], 0, 0.0, 0.0);
            con_tables(g, &g->cell_walls[k * ERG_MAX_CELL_WALLS + j]);
        }
    }
    g->n_ov = geo->n_overlaps;
    for (k = 0; k < g->n_ov; ++k) {
        int a = geo->overlap_cells[2 * k], c = geo->overlap_cells[2 * k + 1];
        if (a < 0 || c < 0 || a >= g->n_cells || c >= g->n_cells || a == c || !finite_all(geo->overlap_portal + 3 * k, 3) ||
            !(geo->overlap_clearance[k] > 0.0))
            return ERG_E_GEOMETRY;
        g->ov_cells[2 * k] = a;
        g->ov_cells[2 * k + 1] = c;
        for (j = 0; j < 3; ++j) g->ov_portal[3 * k + j] = R(geo->overlap_portal[3 * k + j]);
        g->ov_clear[k] = R(geo->overlap_clearance[k]);
    }
    if (!isfinite(geo->moving_k) || !isfinite(geo->moving_dt_max)) return ERG_E_NONFINITE;
    if (geo->moving_k > 0.0 && !(geo->moving_dt_max > 0.0)) return ERG_E_GEOMETRY;
    g->moving_k = geo->moving_k;
    g->moving_dt_max = geo->moving_dt_max;
    for (j = 0; j < NMAX; ++j) g->xm_last[j] = R(NAN);
    g->dyn = g->n_cells > 0;
    g->magic = ERG_MAGIC;
    return 0;
}

static erg_update_status refuse(erg_governor *g, int reason, int index) {
    g->update_status = ERG_UPDATE_REFUSED;
    g->update_reason = reason;
    g->update_index = index;
    return ERG_UPDATE_REFUSED;
}

erg_update_status erg_update_geofence(erg_governor *g, const double *wall_c, const double *wall_d, int n_walls,
                                      const double *cyl_center, const double *cyl_radius,
                                      const double *cyl_max_speed, int n_cylinders, double reaction_time) {
    erg_con *t;
    int i, j, f, max_cell = 0, n_mov = 0, first_mov = -1, ns = 0;
    if (!g || g->magic != ERG_MAGIC) return ERG_UPDATE_REFUSED;
    if (n_walls < 0 || n_cylinders < 0 || (n_walls && (!wall_c || !wall_d)) || (n_cylinders && (!cyl_center || !cyl_radius)))
        return refuse(g, ERG_R_NULL, -1);
    if (!isfinite(reaction_time)) return refuse(g, ERG_R_NOT_FINITE, -1);
    if (reaction_time < 0.0) return refuse(g, ERG_R_REACTION_TIME, -1);
    /* each count bounded before any sum or read (no overflow of int, no read past a short array) */
    if (n_walls > MMAX || n_cylinders > MMAX + ERG_MAX_MOVING) return refuse(g, ERG_R_TOO_MANY, -1);
    for (i = 0; i < g->n_cells; ++i)
        if (g->cell_nw[i] > max_cell) max_cell = g->cell_nw[i];
    for (i = 0; cyl_max_speed && i < n_cylinders; ++i)
        if (cyl_max_speed[i] > 0.0) ++n_mov;
    if (n_walls + n_cylinders - n_mov + max_cell > MMAX || n_mov > ERG_MAX_MOVING) return refuse(g, ERG_R_TOO_MANY, -1);
    t = TARGET(g);
    for (i = 0; i < n_walls; ++i) {
        const double *c = wall_c + 3 * i;
        if (!finite_all(c, 3)) return refuse(g, ERG_R_NOT_FINITE, i);
        double nc = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        if (!(nc > 1e-12 && nc <= 1e12)) return refuse(g, ERG_R_ZERO_NORMAL, i); /* erg.updates.NORMAL_MIN/MAX */
        if (!isfinite(wall_d[i])) return refuse(g, ERG_R_NOT_FINITE, i);
        if (family_for(g, 0, c) < 0) return refuse(g, ERG_R_NO_FAMILY, i);
    }
    for (i = 0; i < n_cylinders; ++i) {
        double sp = cyl_max_speed ? cyl_max_speed[i] : 0.0;
        if (!finite_all(cyl_center + 2 * i, 2) || !isfinite(cyl_radius[i])) return refuse(g, ERG_R_NOT_FINITE, n_walls + i);
        if (!(cyl_radius[i] > 0.0)) return refuse(g, ERG_R_RADIUS, n_walls + i);
        if (!isfinite(sp)) return refuse(g, ERG_R_NOT_FINITE, n_walls + i);
        if (sp < 0.0) return refuse(g, ERG_R_SPEED, n_walls + i);
        if (family_for(g, 1, 0) < 0) return refuse(g, ERG_R_NO_FAMILY, n_walls + i);
        if (sp > 0.0 && first_mov < 0) first_mov = i;
    }
    if (first_mov >= 0 && !(g->moving_k > 0.0)) return refuse(g, ERG_R_NO_DECAY, n_walls + first_mov);
    /* accepted.  Moving cylinders: in force at once (erg.updates.DynamicGeofence._set_moving) */
    g->n_mov = 0;
    g->pace = R(0);
    g->tube = R(0);
    if (first_mov >= 0) {
        double pace = 0.0, tube;
        for (i = 0; i < n_cylinders; ++i)
            if (cyl_max_speed[i] > pace) pace = cyl_max_speed[i];
        tube = g->moving_k * pace;
        for (i = 0; i < n_cylinders; ++i) {
            double s = cyl_max_speed[i];
            if (!(s > 0.0)) continue;
            g->mov_id[g->n_mov] = i;
            g->mov_o[2 * g->n_mov] = R(cyl_center[2 * i]);
            g->mov_o[2 * g->n_mov + 1] = R(cyl_center[2 * i + 1]);
            g->mov_R[g->n_mov] = R(cyl_radius[i] + s * reaction_time);
            g->mov_band[g->n_mov] = R(tube + s * reaction_time);
            ++g->n_mov;
        }
        g->pace = R(pace);
        g->tube = R(tube);
    }
    /* the static constraints: the pending target (a later update replaces a pending one) */
    for (i = 0; i < n_walls; ++i) {
        f = family_for(g, 0, wall_c + 3 * i);
        fence_con(&t[i], 0, -1 - f, wall_c + 3 * i, wall_d[i], 0, 0.0, 0.0);
    }
    ns = n_walls;
    for (i = 0; i < n_cylinders; ++i) {
        if (cyl_max_speed && cyl_max_speed[i] > 0.0) continue;
        f = family_for(g, 1, 0);
        fence_con(&t[ns++], 1, -1 - f, 0, 0.0, cyl_center + 2 * i, cyl_radius[i], 0.0);
    }
    for (i = 0; i < ns; ++i) /* a constraint already in force keeps its own certificate */
        for (j = 0; j < g->n_fence; ++j)
            if (same_geometry(&t[i], &FENCE(g)[j])) {
                t[i].src = FENCE(g)[j].src;
                break;
            }
    for (i = 0; i < ns; ++i) con_tables(g, &t[i]);
    g->n_target = ns;
    g->has_target = 1;
    g->dyn = 1;
    decide(g);
    return g->update_status;
}

const char *erg_update_status_name(erg_update_status s) {
    switch (s) {
    case ERG_UPDATE_OK: return "ok";
    case ERG_UPDATE_PENDING: return "pending";
    case ERG_UPDATE_REFUSED: return "refused";
    case ERG_UPDATE_NONE: return "";
    }
    return "";
}
