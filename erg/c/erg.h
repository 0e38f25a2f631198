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
 * than [p; p_dot].  A bundle with an input delay (schema 2) is governed on the model state
 * predicted over the delay, and each reference channel is returned late by its share of it
 * (erg.delay; "Input delay" below).
 *
 * Geofences that change in flight and non-convex rooms: erg_init_full(&gov,
 * &ERG_BUNDLE, &ERG_GEOMETRY, &opts) also loads the bundle's certified families
 * and cell graph; erg_update_geofence replaces the geofence in flight (in force
 * only once the state satisfies it, else pending with a retreat, as
 * erg.Governor.update_geofence).  Moving obstacles (a cylinder with max_speed > 0) follow
 * erg.Governor's pacing rule (docs/governor.md, "Moving obstacles"): in force at once, never a
 * Lyapunov margin, not in the navigation field; while one is in force every step moves the
 * equilibrium position p_bar by at most U dt (U = the largest max_speed), a field step is
 * accepted only if p_bar stays c + s tau clear of each obstacle's grown disk, and closer than
 * that the step evades (p_bar straight away from the closest disk by U dt); static margins are
 * checked on every step.  The tube constant c / U (one linear solve) is computed offline by
 * `sysid export-c` (ERG_MOVING_K in bundle.h, erg_geometry.moving_k): no solver on board.
 *
 * Rules: no malloc, no global mutable state (everything lives in the
 * erg_governor the caller owns), only <math.h> and <stdint.h>.  Sizes are fixed
 * at compile time by ERG_MAX_STATES, ERG_MAX_CONSTRAINTS (walls plus
 * cylinders in force), ERG_MAX_CELLS, ERG_MAX_CELL_WALLS and ERG_MAX_DELAY_STEPS (the history of
 * an input-delayed bundle, see "Input delay"); define them with -D
 * for EVERY translation unit (erg_init checks that the bundle was compiled with
 * the same values; bundle.h refuses a bundle larger than them).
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

#ifndef ERG_MAX_CELLS
#define ERG_MAX_CELLS 8 /* convex cells of a non-convex room (erg_geometry) */
#endif
#ifndef ERG_MAX_CELL_WALLS
#define ERG_MAX_CELL_WALLS 8 /* walls per cell (a box has 6) */
#endif
#ifndef ERG_MAX_MOVING
#define ERG_MAX_MOVING 4 /* moving cylinders in force at once (erg_update_geofence, max_speed > 0) */
#endif
#ifndef ERG_MAX_DELAY_STEPS
#define ERG_MAX_DELAY_STEPS 64 /* history ring of an input-delayed bundle (see "Input delay" below) */
#endif
#define ERG_DELAY_CACHE 3 /* exp(A h) kept for this many distinct piece lengths h (a steady loop uses 1 or 2) */
#define ERG_MAX_FAMILIES 3 /* wall/horizontal, wall/any, cylinder */
#define ERG_MAX_OVERLAPS (ERG_MAX_CELLS * (ERG_MAX_CELLS - 1) / 2)

#if ERG_MAX_STATES < 6 || ERG_MAX_CONSTRAINTS < 1 || ERG_MAX_MOVING < 1 || ERG_MAX_DELAY_STEPS < 4
#error "ERG_MAX_STATES must be >= 6, ERG_MAX_CONSTRAINTS >= 1, ERG_MAX_MOVING >= 1 and ERG_MAX_DELAY_STEPS >= 4"
#endif

#define ERG_VERSION "1.0.0"
#define ERG_DEFAULT_MAX_BISECTIONS 12
/* Most sub-steps of one erg_step: an Euler increment dt Delta above (zeta - delta) / 2 is split into
 * sub-steps of that size, each checked at the step's measured state (erg.Governor, "Long steps").
 * The same constant as erg.governor.SUBSTEPS_MAX (not an option: both runtimes take the same path). */
#define ERG_SUBSTEPS_MAX 64
#define ERG_MAX_ABS 1e6 /* |component| of x [m, m/s] or p_des [m] at which an input is rejected */

/* Layout tag: the sizes and the precision this translation unit sees.  An
 * exported bundle records it; erg_init refuses a bundle compiled differently
 * from erg.c (their erg_governor layouts would not agree).  ERG_MAX_DELAY_STEPS is mixed in
 * by an odd multiplier (distinct ring sizes give distinct tags for the same other sizes). */
#define ERG_ABI ((uint32_t)((((uint32_t)ERG_MAX_STATES << 20) | ((uint32_t)ERG_MAX_CONSTRAINTS << 8) | \
                             (uint32_t)sizeof(erg_real)) ^ ((uint32_t)ERG_MAX_DELAY_STEPS * 0x9E3779B1u)))

#define ERG_N_PACKED (ERG_MAX_STATES * (ERG_MAX_STATES + 1) / 2)

/* What erg_step did; 0 = ok. */
typedef enum erg_status {
    ERG_OK = 0,            /* v advanced (or kept, if no trial step was safe) */
    ERG_HELD = 1,          /* margin < 0, measured position inside the geofence: v frozen */
    ERG_VIOLATION = 2,     /* margin < 0 and the measured position is outside the geofence: v frozen */
    ERG_INVALID_INPUT = 3, /* x or p_des not finite or >= ERG_MAX_ABS, or dt not finite and > 0: v held */
    ERG_UNINITIALISED = 4, /* invalid input and no reference yet: v is NaN */
    ERG_ERROR = 5,         /* non-finite margin, or the governor was not initialised: v held (NaN if none) */
    ERG_DELAY_FULL = 6     /* input delay: the history ring would overflow at the next step (a loop much faster
                            * than the model rate): v frozen so that the next step can merge (see "Input delay") */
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
#define ERG_E_GEOMETRY 9    /* erg_geometry: bad family kind or P, a cell wall no family covers, a bad overlap */
#define ERG_E_MODEL 10      /* the state map or the equilibrium map is not the model's (erg.bundle.state_map_of,
                             * equilibrium_of): C S != [I3 0]; offset[:3] != 0; unless S = I6 (the
                             * position-velocity basis, offset = 0): C A S != [0 I3], S not in the range of
                             * [C; C A]^T or offset[3:] != -C A C^+ y0; A E != -B; e0 != C^+ y0 - E u0 */
#define ERG_E_DELAY 11      /* input_delay: a delay < 0, dt not > 0, or tau / dt + 3 > ERG_MAX_DELAY_STEPS (the ring
                             * cannot hold the delay at the model rate: build with -DERG_MAX_DELAY_STEPS=...) */

/* Geofences that change in flight (erg_update_geofence) and non-convex rooms (cells): the
 * bundle's certified families and cell graph, as `sysid export-c` writes them (ERG_GEOMETRY in
 * bundle.h).  Everything is copied into the erg_governor at erg_init_full: no pointer is kept. */
#define ERG_FAMILY_WALL_HORIZONTAL 0 /* every wall whose normal is horizontal (P >= C_xy^T C_xy) */
#define ERG_FAMILY_WALL_ANY 1        /* every wall (P >= C^T C) */
#define ERG_FAMILY_CYLINDER 2        /* every vertical cylinder */
typedef struct erg_geometry {
    uint32_t abi;               /* ERG_GEOMETRY_ABI */
    int n_families;             /* <= ERG_MAX_FAMILIES */
    const int *family_kind;     /* (n_families) ERG_FAMILY_* */
    const double *family_P;     /* (n_families, n, n) */
    int n_cells;                /* <= ERG_MAX_CELLS; 0: no cells */
    const int *cell_n_walls;    /* (n_cells), each <= ERG_MAX_CELL_WALLS */
    const double *cell_wall_c;  /* (sum of cell_n_walls, 3), cell after cell */
    const double *cell_wall_d;  /* (sum of cell_n_walls) */
    int n_overlaps;             /* <= ERG_MAX_OVERLAPS */
    const int *overlap_cells;   /* (n_overlaps, 2) */
    const double *overlap_portal;    /* (n_overlaps, 3) [m] */
    const double *overlap_clearance; /* (n_overlaps) [m] */
    /* pacing rule of moving cylinders (erg.updates.pacing_constants, computed offline): the tube
     * radius per m/s of pace, k = sqrt(q) beta dt_max / (1 - exp(-mu dt_max / 2)) [s], for steps
     * at most moving_dt_max [s] apart.  moving_k <= 0: no Lyapunov matrix of the model decays,
     * moving cylinders are refused (ERG_R_NO_DECAY). */
    double moving_k;
    double moving_dt_max;
} erg_geometry;
#define ERG_GEOMETRY_ABI ((uint32_t)(ERG_ABI ^ (((uint32_t)ERG_MAX_CELLS << 26) | ((uint32_t)ERG_MAX_CELL_WALLS << 4) | \
                                                ((uint32_t)ERG_MAX_MOVING << 14))))

/* erg_update_geofence results (the statuses of erg.Governor.update_geofence) */
typedef enum erg_update_status {
    ERG_UPDATE_OK = 0,      /* the new geofence is in force */
    ERG_UPDATE_PENDING = 1, /* the state does not satisfy it yet: the old one stays in force, v retreats */
    ERG_UPDATE_REFUSED = 2, /* malformed or outside the certified families: nothing changed */
    ERG_UPDATE_NONE = 3     /* no update yet */
} erg_update_status;

/* why (erg_governor.update_reason; update_index names the wall or cylinder) */
#define ERG_R_NONE 0
#define ERG_R_NOT_FINITE 1    /* a number is NaN or infinite */
#define ERG_R_ZERO_NORMAL 2   /* a wall normal cannot be normalised (its norm is not in (1e-12, 1e12]) */
#define ERG_R_RADIUS 3        /* a radius <= 0 */
#define ERG_R_SPEED 4         /* a max_speed < 0 */
#define ERG_R_REACTION_TIME 5 /* reaction_time < 0 or not finite */
#define ERG_R_NO_FAMILY 6     /* a constraint no certified family covers */
#define ERG_R_TOO_MANY 7      /* more constraints than ERG_MAX_CONSTRAINTS (static ones, with the cell walls),
                               * or more moving cylinders than ERG_MAX_MOVING */
#define ERG_R_NO_STATE 8      /* pending: no step yet (decided after the first step) */
#define ERG_R_NOT_SATISFIED 9 /* pending: the current state does not satisfy constraint update_index */
#define ERG_R_NULL 10         /* a NULL array with a count > 0, or the governor is not initialised */
#define ERG_R_NO_DECAY 11     /* a max_speed > 0, but no Lyapunov matrix of the model has a decay rate
                               * (erg_geometry.moving_k <= 0): no pace keeps it clear */

/* One constraint with its certificate (internal). */
typedef struct erg_con {
    int kind;                /* 0 wall, 1 cylinder */
    int src;                 /* certificate: >= 0 the bundle's constraint src, < 0 family -1 - src */
    double c[3], d;          /* wall c . p + d >= 0 */
    double center[2], radius, grown, rgd; /* cylinder, radius grown by max_speed * reaction_time; rgd = radius + grown */
    erg_real ch[3], dh;      /* normalised wall */
    erg_real cen[2], rg;     /* cylinder centre and radius + grown */
    erg_real tH[3], th0[2], tinvq; /* its rows of the step's tables, computed in double (wall: H, h0, 1/q;
                                    * cylinder: h0 of its x and y rows) */
} erg_con;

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
    const double *u0;         /* (3) the model's input offset [m] (NULL: zero) */
    const double *y0;         /* (3) the model's output offset [m] (NULL: zero); erg_init checks S, offset and
                               * e0 against them and A, B, C, E (ERG_E_MODEL) */
    const double *input_delay; /* (3) delay of each reference into the plant [s] (NULL: none; see "Input delay") */
    double dt;                /* the model's sample period [s] (sizes the delay ring; unused without a delay) */
} erg_bundle;

/* Input delay (erg.delay, docs/governor.md "Input delay"): the plant is x' = A x + B u(t - tau_j) per
 * channel j.  With tau = max_j tau_j and pad_j = tau - tau_j, erg_step
 *   1. returns v_j pad_j late (the reference chosen pad_j ago), so every channel reaches the plant
 *      exactly tau after the governor chose it;
 *   2. keeps the history of its own references (h, v) covering [t - tau - h, t) in a ring of
 *      ERG_MAX_DELAY_STEPS entries, and uses the reference acting now (chosen tau ago) for the C B v
 *      correction and the observer's input;
 *   3. predicts the model state tau ahead, x <- x_bar(v_i) + exp(A h_i) (x - x_bar(v_i)) over each piece
 *      (h_i, v_i) of [t - tau, t), oldest first (exp(A h) by scaling, Taylor series and squaring, kept
 *      for ERG_DELAY_CACHE distinct h: a jittered loop computes most pieces afresh, n^3 work each);
 *   4. runs the ERG on the predicted state (xm_last is the predicted state).
 * Before the first step the reference in force is the one erg_reset gave (or, after erg_reset(NULL),
 * the first step's).  A hold (invalid input) returns the last reference sent.
 * The ring: erg_init refuses (ERG_E_DELAY) a bundle whose tau / dt + 3 entries exceed it (dt = the
 * model's period).  A loop running faster than that never drops what the window needs: when a push
 * would find the ring full and the oldest entry still needed, the entry is merged into the newest
 * one, which is exact only when both hold the same reference; so a step after which the ring is
 * full and cannot drain at the next step freezes v (ERG_DELAY_FULL; frozen is always safe), and the
 * next push merges exactly.  With a loop r times faster than the model rate, that takes r tau / dt
 * + 3 entries to avoid (a 500 Hz loop of a 100 Hz model with 80 ms: 43 of the default 64). */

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
    erg_real CB[9]; /* C B: the measured velocity less C B v (a state map that inverts [C; C A]) */
    int has_cbv;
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
    int pslot[ERG_MAX_CONSTRAINTS];     /* certificate of each constraint in force: its slot in srcPp */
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
    /* geofences that change in flight and cells (see erg_update_geofence) */
    int m0;                            /* the bundle's own constraints */
    int dyn;                           /* 1 once an update was made or the bundle has cells */
    erg_real srcPp[(ERG_MAX_CONSTRAINTS + ERG_MAX_FAMILIES) * ERG_N_PACKED]; /* every certificate, packed */
    erg_real srcM[(ERG_MAX_CONSTRAINTS + ERG_MAX_FAMILIES) * 9];  /* its C P^-1 C^T */
    double srcMd[(ERG_MAX_CONSTRAINTS + ERG_MAX_FAMILIES) * 9]; /* the same in double (tables of new constraints) */
    double Gd[9], g0d[3];
    erg_real src_pabs[ERG_MAX_CONSTRAINTS + ERG_MAX_FAMILIES], src_phi[ERG_MAX_CONSTRAINTS + ERG_MAX_FAMILIES];
    int n_fam, fam_kind[ERG_MAX_FAMILIES];
    erg_con cons[2][ERG_MAX_CONSTRAINTS]; /* cons[fi]: in force (plus the cell's walls); cons[1 - fi]: pending */
    int fi, n_fence, n_target, has_target;
    int n_cells, cell_nw[ERG_MAX_CELLS], cell, target_cell, switches;
    erg_con cell_walls[ERG_MAX_CELLS * ERG_MAX_CELL_WALLS];
    int n_ov, ov_cells[ERG_MAX_OVERLAPS * 2];
    erg_real ov_portal[ERG_MAX_OVERLAPS * 3], ov_clear[ERG_MAX_OVERLAPS];
    int route_valid, route_cell, route_goal, route_k;
    erg_real route_key[3], route_pdes[3];
    erg_real xm_last[ERG_MAX_STATES];
    /* input delay (see "Input delay"); has_delay = 0: none */
    int has_delay, dl_started, dl_head, dl_len, has_sent;
    erg_real dl_tau, dl_pad[3], dl_span;       /* times in erg_real (the float build's step has no double) */
    erg_real dl_h[ERG_MAX_DELAY_STEPS];        /* ring, oldest at dl_head: v was in force for h seconds */
    erg_real dl_v[ERG_MAX_DELAY_STEPS * 3], dl_before[3], sent[3];
    erg_real Afull[ERG_MAX_STATES * ERG_MAX_STATES];
    erg_real dl_key[ERG_DELAY_CACHE];          /* h of each cached exp(A h) (0: empty) */
    unsigned long dl_used[ERG_DELAY_CACHE];    /* last use (least recently used is replaced) */
    unsigned long dl_clock;
    erg_real dl_phi[ERG_DELAY_CACHE * ERG_MAX_STATES * ERG_MAX_STATES];
    erg_real dl_phi_err[ERG_DELAY_CACHE];      /* float build: bound on ||exp^(A h) - exp(A h)||_inf */
    erg_real dl_g0, dl_gk;                     /* float build: rounding constants of the Taylor series */
    erg_update_status update_status; /* of the last erg_update_geofence (read-only) */
    int update_reason, update_index; /* ERG_R_* and the constraint concerned: refused, the index in the update
                                      * (walls first, then cylinders); pending, the index among the static
                                      * constraints of the update (moving ones are never pending) and the cell's walls */
    /* moving cylinders (pacing rule) */
    double moving_k, moving_dt_max;  /* erg_geometry's */
    int n_mov, mov_id[ERG_MAX_MOVING]; /* in force; mov_id: index among the update's cylinders */
    erg_real mov_o[2 * ERG_MAX_MOVING], mov_R[ERG_MAX_MOVING], mov_band[ERG_MAX_MOVING]; /* centre, r + s tau, c + s tau */
    erg_real pace, tube;              /* U = max s [m/s], c = moving_k U [m] */
    /* diagnostics of the pacing rule (read-only) */
    int evading;       /* the moving cylinder the last paced step evaded (its index among the update's
                        * cylinders), -1: none; as erg.Governor's diagnostics.evading it is set by each
                        * step that runs the pacing rule (status ok) and kept by the others */
    int evade_blocked; /* the last step's evasion failed the static margins at every halving: v held */
    int dt_over;       /* the last step ran the pacing rule with dt > moving_dt_max (outside its guarantee) */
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

/* "ok", "held", "violation", "invalid-input", "uninitialised", "error", "delay-full" */
const char *erg_status_name(erg_status s);

/* erg_init_options plus the bundle's families and cells (geo may be NULL: none).  A bundle
 * with cells MUST be loaded this way (bundle.h: ERG_GEOMETRY). */
int erg_init_full(erg_governor *g, const erg_bundle *b, const erg_geometry *geo, const erg_options *opt);

/* Replace the geofence in flight (erg.Governor.update_geofence): walls (n_walls, 3) c and d,
 * admissible c . p + d >= 0; vertical cylinders (n_cylinders, 2) centre, radius and max_speed
 * (NULL: all 0).  A cylinder with max_speed s > 0 is a moving obstacle (a fix, its true centre;
 * reaction_time tau: the longest time to the next fix): in force at once as the disk of radius
 * r + s tau, never pending, enforced by the pacing rule (top of this file), not by a margin.
 * The lists replace the whole geofence (the bundle's included; cells stay).  Each constraint
 * takes its certified family's P (one identical to a constraint in force keeps that one's).
 * ERG_UPDATE_OK: in force; ERG_UPDATE_PENDING: the state does not satisfy it yet, the old
 * constraints stay in force and the reference retreats inside them until it does (checked
 * after every erg_step); ERG_UPDATE_REFUSED: nothing changed (update_reason, update_index). */
erg_update_status erg_update_geofence(erg_governor *g, const double *wall_c, const double *wall_d, int n_walls,
                                      const double *cyl_center, const double *cyl_radius,
                                      const double *cyl_max_speed, int n_cylinders, double reaction_time);

/* "ok", "pending", "refused", "" */
const char *erg_update_status_name(erg_update_status s);

#endif /* ERG_H */
