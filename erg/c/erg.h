/* Explicit Reference Governor runtime in C99: the flight-side twin of erg.Governor.
 *
 * A bundle exported by `sysid export-c BUNDLE --out DIR` (DIR/bundle.h, a
 * `static const erg_bundle ERG_BUNDLE`) is loaded once with erg_init(); then
 * at every motion-capture frame
 *
 *     erg_status s = erg_step(&gov, x, p_des, dt, v);
 *
 * with x = [p (m); p_dot (m/s)] measured, p_des the requested position [m],
 * dt the time since the previous step [s]; v (3) receives the reference [m] to
 * hand to the position controller.  The equations, the guarantee and every
 * status are those of erg.Governor.step (docs/governor.md): clamped dynamic
 * safety margin, navigation field (with optional circulation), the checked
 * Euler step halved until Gamma_i(v_new) - V_i(x, v_new) >= 0 holds for every
 * constraint, and the reduced-order observer for models with more states
 * than [p; p_dot].
 *
 * Rules: no malloc, no global mutable state (everything lives in the
 * erg_governor the caller owns), only <math.h> and <stdint.h>.  Sizes are fixed
 * at compile time by ERG_MAX_STATES and ERG_MAX_CONSTRAINTS (walls plus
 * cylinders); define them with -D for EVERY translation unit (erg_init checks
 * that the bundle was compiled with the same values).
 *
 * Precision: ERG_REAL (default double).  -DERG_REAL=float computes the step
 * in single precision (the Cortex-M4F FPU) and tightens every safety check by
 * a bound on the float rounding (see erg.c, "Single precision"), so rounding
 * cannot turn a certified step into a crossing.  The API stays in double.
 */
#ifndef ERG_H
#define ERG_H

#include <stdint.h>

#ifndef ERG_REAL
#define ERG_REAL double
#endif
typedef ERG_REAL erg_real;

#ifndef ERG_MAX_STATES
#define ERG_MAX_STATES 12
#endif
#ifndef ERG_MAX_CONSTRAINTS
#define ERG_MAX_CONSTRAINTS 32
#endif

#if ERG_MAX_STATES < 6 || ERG_MAX_CONSTRAINTS < 1
#error "ERG_MAX_STATES must be >= 6 and ERG_MAX_CONSTRAINTS >= 1"
#endif

#define ERG_VERSION "1.0.0"
#define ERG_DEFAULT_MAX_BISECTIONS 12
#define ERG_MAX_ABS 1e6 /* |component| of x [m, m/s] or p_des [m] at which an input is rejected */

/* Layout tag: the sizes and the precision this translation unit sees.  An
 * exported bundle records it; erg_init refuses a bundle compiled differently
 * from erg.c (their erg_governor layouts would not agree). */
#define ERG_ABI ((uint32_t)(((uint32_t)ERG_MAX_STATES << 20) | ((uint32_t)ERG_MAX_CONSTRAINTS << 8) | \
                            (uint32_t)sizeof(erg_real)))

#define ERG_N_PACKED (ERG_MAX_STATES * (ERG_MAX_STATES + 1) / 2)

/* What erg_step did; 0 = ok. */
typedef enum erg_status {
    ERG_OK = 0,            /* v advanced (or kept, if no trial step was safe) */
    ERG_HELD = 1,          /* margin < 0, measured position inside the geofence: v frozen */
    ERG_VIOLATION = 2,     /* margin < 0 and the measured position is outside the geofence: v frozen */
    ERG_INVALID_INPUT = 3, /* x or p_des not finite or >= ERG_MAX_ABS, or dt not finite and > 0: v held */
    ERG_UNINITIALISED = 4, /* invalid input and no reference yet: v is NaN */
    ERG_ERROR = 5          /* non-finite margin, or the governor was not initialised: v held (NaN if none) */
} erg_status;

/* erg_init return codes (0 = ok) */
#define ERG_E_NULL 1        /* a NULL pointer where an array is needed */
#define ERG_E_ABI 2         /* bundle compiled with other ERG_MAX_* / ERG_REAL than erg.c */
#define ERG_E_SIZE 3        /* more states or constraints than ERG_MAX_STATES / ERG_MAX_CONSTRAINTS */
#define ERG_E_NONFINITE 4   /* a bundle number is NaN or infinite */
#define ERG_E_PARAMETER 5   /* kappa, eta <= 0, or not zeta > delta >= 0, or circulation < 0 */
#define ERG_E_CERTIFICATE 6 /* a P is not symmetric positive definite */
#define ERG_E_GEOFENCE 7    /* a wall normal is zero or a radius not > 0 */
#define ERG_E_OBSERVER 8    /* the observer basis U does not fit the model */

/* A verified controller bundle: pointers to row-major arrays (written by
 * `sysid export-c`).  Constraint order: walls, then cylinders. */
typedef struct erg_bundle {
    uint32_t abi;             /* ERG_ABI of the translation unit that holds the bundle */
    int n_states;             /* n */
    int n_walls, n_cylinders; /* m = n_walls + n_cylinders */
    const double *A;          /* (n, n) continuous model x' = A x + B v */
    const double *B;          /* (n, 3) */
    const double *C;          /* (3, n) position output */
    const double *S;          /* (n, 6) x_model = S (x - offset) */
    const double *offset;     /* (6) */
    const double *E;          /* (n, 3) equilibrium x_bar(v) = E v + e0 */
    const double *e0;         /* (n) */
    const double *wall_c;     /* (n_walls, 3) admissible c . p + d >= 0 */
    const double *wall_d;     /* (n_walls) */
    const double *cyl_center; /* (n_cylinders, 2) vertical cylinders, admissible outside */
    const double *cyl_radius; /* (n_cylinders) [m] */
    const double *P;          /* (m, n, n) one Lyapunov matrix per constraint */
    double kappa, eta, zeta, delta;
    int n_unmeasured;         /* k: columns of U (0 when [p; p_dot] fixes the model state) */
    const double *U;          /* (n, k) orthonormal complement of range(S) */
    int observer;             /* 1: predict U^T x_model with the model; 0: take it at the equilibrium */
    const char *bundle_id;    /* sha256 of the bundle's canonical content */
} erg_bundle;

/* Options of erg_init_options (erg_init uses ERG_DEFAULT_OPTIONS). */
typedef struct erg_options {
    double circulation; /* gain of the tangential term around cylinders (0 = off), >= 0 */
    int max_bisections; /* halvings of a step before v is kept */
} erg_options;

/* The governor: configuration, state and the last step's diagnostics.  The
 * caller owns the memory (a static or stack object); all fields are private
 * except the diagnostics block, which is read-only. */
typedef struct erg_governor {
    uint32_t magic;
    int n, mw, mc, m, k, observer, identity_map, has_offset, has_ginv, max_bisections;
    erg_real kappa, eta, zeta, delta, inv_band, circulation;
    erg_real S[ERG_MAX_STATES * 6], offset[6], E[ERG_MAX_STATES * 3], e0[ERG_MAX_STATES];
    erg_real U[ERG_MAX_STATES * ERG_MAX_STATES];
    erg_real UAS[ERG_MAX_STATES * 6], UB[ERG_MAX_STATES * 3], UE[ERG_MAX_STATES * 3], Ue0[ERG_MAX_STATES];
    erg_real Auu[ERG_MAX_STATES * ERG_MAX_STATES];
    erg_real Phi[ERG_MAX_STATES * ERG_MAX_STATES], Gint[ERG_MAX_STATES * ERG_MAX_STATES];
    double obs_dt;
    int obs_valid;
    erg_real H[2 * ERG_MAX_CONSTRAINTS * 3], h0[2 * ERG_MAX_CONSTRAINTS]; /* [walls; cyl x; cyl y] */
    erg_real Fw[ERG_MAX_CONSTRAINTS * 3], fw0[ERG_MAX_CONSTRAINTS];     /* wall repulsion weights */
    erg_real c_hat[ERG_MAX_CONSTRAINTS * 3], d_hat[ERG_MAX_CONSTRAINTS];
    erg_real center[ERG_MAX_CONSTRAINTS * 2], radius[ERG_MAX_CONSTRAINTS], zeta_c[ERG_MAX_CONSTRAINTS];
    erg_real inv_q[ERG_MAX_CONSTRAINTS];
    erg_real m00[ERG_MAX_CONSTRAINTS], m11[ERG_MAX_CONSTRAINTS], m01x2[ERG_MAX_CONSTRAINTS];
    erg_real Pp[ERG_MAX_CONSTRAINTS * ERG_N_PACKED];
    erg_real p_abs[ERG_MAX_CONSTRAINTS], cyl_phi[ERG_MAX_CONSTRAINTS]; /* rounding bounds (float) */
    erg_real rb_e, rb_v, rb_16, rb_4, rb_3;                             /* gamma_K = K u / (1 - K u) */
    erg_real G[9], g0[3], Ginv[9];
    /* state */
    int has_v, has_gamma, z_valid;
    erg_real v[3], gamma_v[ERG_MAX_CONSTRAINTS], z[ERG_MAX_STATES], y_prev[6], v_prev[3];
    /* diagnostics of the last erg_step (read-only) */
    erg_status status;
    erg_real last_delta;    /* dynamic safety margin used (0 when held) */
    erg_real step_fraction; /* accepted fraction of the proposed step (0 = none) */
    erg_real gamma[ERG_MAX_CONSTRAINTS], V[ERG_MAX_CONSTRAINTS]; /* at the returned v */
    erg_real eps[ERG_MAX_CONSTRAINTS]; /* float build: the rounding bound the accepted margin beat */
} erg_governor;

extern const erg_options ERG_DEFAULT_OPTIONS;

/* Load a bundle; 0 or an ERG_E_* code (then g is unusable: erg_step returns ERG_ERROR). */
int erg_init(erg_governor *g, const erg_bundle *b);
int erg_init_options(erg_governor *g, const erg_bundle *b, const erg_options *opt);

/* Set the applied reference to v0 [m]; v0 = NULL (or not finite): start from the
 * next measured position (the reference whose equilibrium is there). */
void erg_reset(erg_governor *g, const double v0[3]);

/* Advance the applied reference by one control period; writes v (3) [m]. */
erg_status erg_step(erg_governor *g, const double x[6], const double p_des[3], double dt, double v[3]);

/* "ok", "held", "violation", "invalid-input", "uninitialised", "error" */
const char *erg_status_name(erg_status s);

#endif /* ERG_H */
