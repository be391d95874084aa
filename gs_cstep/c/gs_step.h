/*
 * gs_step.h - the gain-scheduled core's step in C99 for firmware (no malloc, no I/O).
 *
 * A line-by-line port of gs_core/controller.py (Controller.step) for the thesis model (4.4)
 * and for the profile model of a vehicle flown through attitude setpoints
 * (gs_core/profile_model.py: the attitude lags of a vehicle profile, y = (x, y, z, theta, phi,
 * psi), the state predictor over the transport delay, u = the attitude setpoint):
 * output feedback y = (x, y, z, psi) with the observer, or state feedback y = x (12); the
 * "sector" scheduler of gs_core/schedule.py (eq. 6.1 with its hysteresis) or the "fixed" one;
 * P (sections 5.1, 5.2) or PI ((2.18), sigma_ss = 0) control; input saturation with the tilt
 * limit (braking u2, u3 on the commanded attitude, docs/design.md "Tilt limit"); anti-windup by
 * conditional integration; the observer (2.4): current-estimator correction with the L active
 * since the previous step, prediction by one RK4 step of the model (4.4) with the consistent
 * gravity term (zdd = u1 cos(theta) cos(phi) - g - k3/m zd).
 *
 * One source, two uses: `gsq export` copies it beside a generated gs_table.h (firmware), and
 * the runtime backend gs_cstep compiles it once at install time and passes the table as data
 * (docs/backend.md).
 *
 * Frames and units as in the Python core: world ENU, body FLU, ZYX Euler angles, SI, rad.
 * State x = (x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid, psid);
 * u = (u1 thrust/mass m/s^2, u2 pitch, u3 roll, u4 yaw angular accelerations rad/s^2).
 *
 * The gain table comes from `gsq export --table table.npz --out DIR` (DIR/gs_table.h defines
 * `static const gs_table_t GS_TABLE`; include it in exactly one .c file).
 *
 * Usage:
 *     #include "gs_table.h"
 *     static gs_ctl_t ctl;
 *     gs_reset(&ctl, &GS_TABLE);
 *     every dt = GS_DT seconds:
 *         double u[4];
 *         int rc = gs_step(&ctl, have_new_sample ? y : NULL, r, 4, u);
 *
 * Agreement with the Python core: compiled with -std=c99 -ffp-contract=off (no implicit fused
 * multiply-add, which would change rounding) against the same libm, the outputs equal gs_core's
 * bit for bit where numpy's matrix-vector product runs OpenBLAS' x86-64 FMA kernel (the dot
 * products here use its summation order with explicit, correctly rounded fma()), and to about
 * 2e-14 relative with other BLAS kernels (tests/tools/test_export_c.py,
 * tests/gs_cstep/test_controller.py, docs/backend.md).
 */
#ifndef GS_STEP_H
#define GS_STEP_H

#include <math.h>

#ifdef __cplusplus
extern "C" {
#endif

#define GS_NX 12   /* model state */
#define GS_NY 4    /* measurement and reference (x, y, z, psi) */
#define GS_NU 4    /* input */
#define GS_NR_FULL 16 /* full reference (x_ref (12), u_ref (4)) */
#define GS_NY_MEAS 6  /* profile model: measurement (x, y, z, theta, phi, psi) */
#define GS_MAX_DELAY 64 /* profile model: largest transport delay, steps */

/* Return codes of gs_step. On any error the controller state is left as it was (the
 * scheduler included, as in the Python core). */
enum {
    GS_OK = 0,
    GS_E_ARG = 1,         /* NULL pointer or r_len not 4 or 16 */
    GS_E_NOINIT = 2,      /* the first step needs a measurement */
    GS_E_NONFINITE = 3,   /* y or r holds NaN or inf */
    GS_E_DIVERGED = 4,    /* non-finite input (diverged estimate) */
    GS_E_DIVERGED_PRED = 5 /* non-finite observer prediction (diverged estimate) */
};

/* gs_table_t.scheduler */
enum { GS_SCHED_SECTOR = 0, GS_SCHED_FIXED = 1 };

/* gs_table_t.model */
enum { GS_MODEL_THESIS = 0, GS_MODEL_PROFILE = 1 };

/* gs_table_t.max_tilt without a tilt limit (the box of section 6.4 alone) */
#define GS_NO_TILT_LIMIT INFINITY

/* A gain table and the controller's options (see gsq export). Arrays are row-major. */
typedef struct {
    int n_sectors;            /* n, sectors of width 2 pi / n */
    int nk;                   /* columns of K: 12 (P) or 16 (PI: [K1 K2]) */
    double dt;                /* fixed step, s */
    double g;                 /* gravity, m/s^2 */
    double drag[6];           /* k1/m, k2/m, k3/m, k4 l/I1, k5 l/I2, k6/I3 (Params.drag) */
    double u_lo[GS_NU];       /* saturation: u1_min, -u_ang_max */
    double u_hi[GS_NU];       /*             u1_max, +u_ang_max */
    double sector_width;      /* 2 pi / n, rad */
    double keep;              /* sector_width / 2 + hysteresis, rad */
    const double *psi_star;   /* [n] sector centres (k + 1/2) sector_width */
    const double *K;          /* [n][4][nk] */
    const double *L;          /* [n][12][4] ([n][12][6] for the profile model) */
    const double *K_fixed;    /* [4][nk], active before the first selection */
    const double *L_fixed;    /* [12][4] ([12][6]) */
    const char *hash;         /* gs_core table content hash (sha256 hex) */
    /* options of the controller (format 2) */
    int scheduler;            /* GS_SCHED_SECTOR or GS_SCHED_FIXED */
    int ny;                   /* measurement length: 4 output feedback (6 for the profile model),
                                 12 state feedback */
    double psi_fixed;         /* psi* of the fixed scheduler, rad */
    double max_tilt;          /* tilt limit, rad, or GS_NO_TILT_LIMIT */
    double brake[2];          /* braking deceleration of the tilt limit (u2, u3), rad/s^2 */
    /* the profile model (format 3; all zero, the thesis model, when left out) */
    int model;                /* GS_MODEL_THESIS or GS_MODEL_PROFILE */
    double coef[6];           /* wn^2, 2 zeta wn of theta, phi, psi (ProfileModel.coef) */
    int n_delay;              /* steps every channel is equalised to, <= GS_MAX_DELAY */
    int hold[GS_NU];          /* per channel: n_delay - its own delay, steps */
    int preview;              /* 1: the caller passes the reference n_delay steps ahead */
    double max_yaw_offset;    /* |psi_sp - psi_ref| bound, rad */
    /* the profile's quadratic drag (format 5; 0, a linear drag only, when left out) */
    double drag_quadratic;    /* 1/m, per axis of the yaw frame (VehicleProfile.drag_quadratic) */
} gs_table_t;

/* The controller: everything Controller.step keeps between steps. */
typedef struct {
    const gs_table_t *t;
    double x_hat[GS_NX];      /* predicted estimate for the next step (x^-) */
    double sigma[GS_NY];      /* integrator (PI) */
    double u[GS_NU];          /* last saturated input */
    int saturated[GS_NU];     /* which inputs the last step clipped */
    int initialised;
    double att[4];            /* tilt limit: commanded (theta, theta', phi, phi') */
    int have_att;             /* att is set (after the first step or gs_reset_at) */
    /* scheduler */
    int sector;               /* active sector, -1 before the first selection */
    double psi_star;          /* unwrapped centre of the active sector, NaN before */
    long switches;
    const double *K;          /* active gains */
    const double *L;
    long steps, measurements;
    /* profile model: the last n_delay + 1 computed inputs (oldest first) and, with preview,
     * the last n_delay output references (oldest first) */
    double ubuf[GS_MAX_DELAY + 1][GS_NU];
    int have_ubuf;
    double rbuf[GS_MAX_DELAY][GS_NY];
    int have_rbuf;
} gs_ctl_t;

/* Controller.reset(): zero estimate and integrator, u = (g, 0, 0, 0), scheduler reset. */
void gs_reset(gs_ctl_t *c, const gs_table_t *t);

/* Controller.reset(x_hat0): as gs_reset, then the estimate starts at x_hat0 (12). */
void gs_reset_at(gs_ctl_t *c, const gs_table_t *t, const double x_hat0[GS_NX]);

/* Controller.step(y, r): one fixed step.
 *   y      new measurement (x, y, z, psi) (t->ny = 4; yaw wrapped or not), (x, y, z, theta,
 *          phi, psi) (t->ny = 6, the profile model) or the full state (t->ny = 12), or NULL;
 *   r      reference, r_len = 4: (x, y, z, psi) (psi unwrapped), or r_len = 16:
 *          (x_ref (12), u_ref (4)) as gs_core.reference.full_reference;
 *   u_out  the saturated input (4).
 * Returns GS_OK or an error code (u_out and the controller untouched on error). */
int gs_step(gs_ctl_t *c, const double *y, const double *r, int r_len, double u_out[GS_NU]);

/* Helpers shared with the step (exposed for tests). */
double gs_wrap_pi(double a);  /* to (-pi, pi], as gs_core.angles.wrap_pi */
void gs_rk4_step(const gs_table_t *t, const double x[GS_NX], const double u[GS_NU], double h,
                 double out[GS_NX]);
void gs_sector_update(gs_ctl_t *c, double psi);

/* n RK4 steps of (4.4) over h each, in place, u held (the simulated plant's integrator,
 * sim/plant.py); w: constant external acceleration (3, world ENU, m/s^2) or NULL. */
void gs_rk4_steps(double g, const double drag[6], double x[GS_NX], const double u[GS_NU],
                  const double *w, double h, long n);

/* gs_rk4_steps for each of n_runs independent runs (the batched plant and observer,
 * sim/batch.py), arrays run-major: g (n_runs), drag (n_runs x 6), x (n_runs x 12, in place),
 * u (n_runs x 4), w (n_runs x 3) or NULL. Each run gives the bits gs_rk4_steps gives it. */
void gs_rk4_steps_batch(long n_runs, const double *g, const double *drag, double *x,
                        const double *u, const double *w, double h, long n);

/* gs_step for each of n_runs controllers c[k] (the batched sweep with the C step backend,
 * sim/batch.py), all on the same kind of table: run k, if active[k], steps c[k] with the
 * measurement y + y_len k (y: n_runs x y_len, y_len = the table's ny) and the shared
 * reference r (r_len 4 or 16) into u_out + 4 k, and rc[k] is gs_step's return code (GS_OK for
 * an inactive run, which is left untouched). For every run it then writes what the offline
 * loop records after a step: sector[k], psi_star[k], saturated[4 k ..] (0/1) and the estimate
 * for the next step x_hat[12 k ..]. Each run gets exactly the bits gs_step gives it alone. */
void gs_step_batch(long n_runs, gs_ctl_t *c, const unsigned char *active, const double *y,
                   int y_len, const double *r, int r_len, double *u_out, int *rc, int *sector,
                   double *psi_star, unsigned char *saturated, double *x_hat);

#ifdef __cplusplus
}
#endif

#endif /* GS_STEP_H */
