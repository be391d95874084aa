/*
 * gs_step.c - C99 port of gs_core/controller.py Controller.step (thesis model or profile model;
 * output or state feedback; sector or fixed scheduler; P/PI; tilt limit). See gs_step.h. Each block names the Python lines it mirrors; operation
 * order follows the Python expressions so that rounding matches.
 *
 * Build: cc -std=c99 -O2 -ffp-contract=off -c gs_step.c   (link with -lm)
 */
#include "gs_step.h"

#include <math.h>
#include <stddef.h>

#define GS_PI 3.141592653589793          /* math.pi */
#define GS_TWO_PI (2.0 * GS_PI)           /* gs_core.angles.TWO_PI */

/* ---- Python float semantics --------------------------------------------------------- */

/* gs_core.angles.wrap_pi */
double gs_wrap_pi(double a)
{
    a = fmod(a + GS_PI, GS_TWO_PI);
    if (a <= 0.0)
        a += GS_TWO_PI;
    return a - GS_PI;
}

/* Python's x % w for floats (CPython float_rem) */
static double py_mod(double x, double w)
{
    double mod = fmod(x, w);
    if (mod != 0.0) {
        if ((w < 0) != (mod < 0))
            mod += w;
    } else {
        mod = copysign(0.0, w);
    }
    return mod;
}

/* Python's x // w for floats (CPython _float_div_mod) */
static double py_floordiv(double x, double w)
{
    double mod = fmod(x, w);
    double div = (x - mod) / w;
    double floordiv;
    if (mod != 0.0) {
        if ((w < 0) != (mod < 0))
            div -= 1.0;
    }
    if (div != 0.0) {
        floordiv = floor(div);
        if (div - floordiv > 0.5)
            floordiv += 1.0;
    } else {
        floordiv = copysign(0.0, x / w);
    }
    return floordiv;
}

/* Python's round(x) (half to even) */
static double py_round(double x)
{
    double r = round(x);
    if (fabs(x - r) == 0.5)
        r = 2.0 * round(x / 2.0);
    return r;
}

/* The dot product a . b (n a multiple of 4) in the order of numpy's matrix-vector product
 * (OpenBLAS' dgemv kernel for x86-64 with FMA, the numpy core's K @ xi and L @ innov): four
 * lanes l[i % 4] accumulated with fused multiply-adds, then (l0 + l2) + (l1 + l3). fma() is
 * correctly rounded (C99), so this order gives the same bits on every conforming compiler and
 * libm, and the numpy core's bits where numpy runs that kernel (docs/backend.md). */
static double dot(const double *a, const double *b, int n)
{
    double l[4] = {0.0, 0.0, 0.0, 0.0};
    int i;
    for (i = 0; i < n; i++)
        l[i & 3] = fma(a[i], b[i], l[i & 3]);
    return (l[0] + l[2]) + (l[1] + l[3]);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* ---- the models (gs_core/model.py _f, gs_core/profile_model.py _f_profile, rk4_lists) ---- */

/* what a model's right-hand side needs: gravity, Params.drag and the profile's lag coefficients */
typedef struct {
    double g;
    const double *d;
    const double *coef;   /* wn^2, 2 zeta wn of theta, phi, psi (profile model only) */
    double dq;            /* quadratic drag, 1/m (profile model only; 0: none) */
} model_ctx;

typedef void (*model_fn)(const model_ctx *m, const double *x, const double *u, const double *w,
                         double *out);

/* the translational rows of (4.4), shared by both models: the kinematics (rows 0-5) and the
 * thrust along the body z axis with drag and the consistent gravity term (rows 6-8); w:
 * external acceleration (3, world ENU) or NULL */
static void translation_f(const model_ctx *m, const double *x, double u1, const double *w,
                          double *out)
{
    const double g = m->g, *d = m->d;
    const double th = x[3], ph = x[4], ps = x[5];
    const double vx = x[6], vy = x[7], vz = x[8];
    const double cth = cos(th), sth = sin(th);
    const double cph = cos(ph), sph = sin(ph);
    const double cps = cos(ps), sps = sin(ps);
    double ax = u1 * (cps * sth * cph + sps * sph) - d[0] * vx;
    double ay = u1 * (sps * sth * cph - cps * sph) - d[1] * vy;
    double az = u1 * (cth * cph) - g - d[2] * vz;   /* consistent gravity term */
    if (m->dq != 0.0) {
        /* gs_core.profile_model.quadratic_drag: dq w |w| per axis of the yaw frame,
         * w = Rz(-psi) v, turned back to world ENU (the same operations, in the same order) */
        const double dq = m->dq;
        const double wx = cps * vx + sps * vy;
        const double wy = -sps * vx + cps * vy;
        const double qx = dq * wx * fabs(wx), qy = dq * wy * fabs(wy);
        ax += -(cps * qx - sps * qy);
        ay += -(sps * qx + cps * qy);
        az += -dq * vz * fabs(vz);
    }
    if (w != NULL) {
        ax += w[0];
        ay += w[1];
        az += w[2];
    }
    out[0] = vx;
    out[1] = vy;
    out[2] = vz;
    out[3] = x[9];
    out[4] = x[10];
    out[5] = x[11];
    out[6] = ax;
    out[7] = ay;
    out[8] = az;
}

/* (4.4): u = (u1, u2, u3, u4), the angular accelerations with the angular drag */
static void model_f(const model_ctx *m, const double *x, const double *u, const double *w,
                    double *out)
{
    const double *d = m->d;
    translation_f(m, x, u[0], w, out);
    out[9] = u[1] - d[3] * x[9];
    out[10] = u[2] - d[4] * x[10];
    out[11] = u[3] - d[5] * x[11];
}

/* the profile model: (4.4)'s translation behind the attitude lags
 * a'' = wn^2 (a_sp - a) - 2 zeta wn a'; u = (u1, theta_sp, phi_sp, psi_sp), psi_sp - psi the
 * short way round (math.remainder) */
static void profile_f(const model_ctx *m, const double *x, const double *u, const double *w,
                      double *out)
{
    const double *c = m->coef;
    double e = u[3] - x[5];
    translation_f(m, x, u[0], w, out);
    if (!(-GS_PI <= e && e <= GS_PI))
        e = remainder(e, 2.0 * GS_PI);
    out[9] = c[0] * (u[1] - x[3]) - c[1] * x[9];
    out[10] = c[2] * (u[2] - x[4]) - c[3] * x[10];
    out[11] = c[4] * e - c[5] * x[11];
}

/* gs_core.model.rk4_lists: one classical RK4 step of f, u (and w) held over h */
static void rk4(model_fn f, const model_ctx *m, const double *x, const double *u, const double *w,
                double h, double *out)
{
    double k1[GS_NX], k2[GS_NX], k3[GS_NX], k4[GS_NX], xt[GS_NX];
    const double hh = 0.5 * h;
    double h6;
    int i;
    f(m, x, u, w, k1);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k1[i];
    f(m, xt, u, w, k2);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k2[i];
    f(m, xt, u, w, k3);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + h * k3[i];
    f(m, xt, u, w, k4);
    h6 = h / 6.0;
    for (i = 0; i < GS_NX; i++)
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

/* the table's model: its right-hand side and context */
static model_fn table_model(const gs_table_t *t, model_ctx *m)
{
    m->g = t->g;
    m->d = t->drag;
    m->coef = t->coef;
    m->dq = (t->model == GS_MODEL_PROFILE) ? t->drag_quadratic : 0.0;
    return (t->model == GS_MODEL_PROFILE) ? profile_f : model_f;
}

void gs_rk4_step(const gs_table_t *t, const double x[GS_NX], const double u[GS_NU], double h,
                 double out[GS_NX])
{
    model_ctx m;
    table_model(t, &m);
    m.dq = 0.0;   /* (4.4): the thesis model's rows, whatever the table */
    rk4(model_f, &m, x, u, NULL, h, out);
}

void gs_rk4_steps(double g, const double drag[6], double x[GS_NX], const double u[GS_NU],
                  const double *w, double h, long n)
{
    double tmp[GS_NX];
    model_ctx m;
    long k;
    int i;
    m.g = g;
    m.d = drag;
    m.coef = NULL;
    m.dq = 0.0;
    for (k = 0; k < n; k++) {
        rk4(model_f, &m, x, u, w, h, tmp);
        for (i = 0; i < GS_NX; i++)
            x[i] = tmp[i];
    }
}

/* gs_rk4_steps for each of n_runs runs, run after run: run r's state x[12 r .. 12 r + 11] (in
 * place), input u[4 r ..], gravity g[r], drag[6 r ..] and wind w[3 r ..] (w NULL: none) */
void gs_rk4_steps_batch(long n_runs, const double *g, const double *drag, double *x,
                        const double *u, const double *w, double h, long n)
{
    long r;
    for (r = 0; r < n_runs; r++)
        gs_rk4_steps(g[r], drag + 6 * r, x + GS_NX * r, u + GS_NU * r,
                     (w != NULL) ? w + 3 * r : NULL, h, n);
}

/* columns of L: the measured outputs of the table's model (4, or 6 for the profile model) */
static int l_cols(const gs_table_t *t)
{
    return (t->model == GS_MODEL_PROFILE) ? GS_NY_MEAS : GS_NY;
}

/* ---- the schedulers (gs_core/schedule.py SectorScheduler, FixedScheduler) ----------- */

void gs_sector_update(gs_ctl_t *c, double psi)
{
    const gs_table_t *t = c->t;
    int k;
    double kf, centre;
    if (t->scheduler == GS_SCHED_FIXED) {        /* FixedScheduler.update */
        c->sector = 0;
        c->psi_star = t->psi_fixed;
        return;
    }
    if (c->sector >= 0 && fabs(psi - c->psi_star) <= t->keep)
        return;                                   /* inside the sector + hysteresis band */
    kf = py_floordiv(py_mod(psi, GS_TWO_PI), t->sector_width);   /* (6.1) */
    k = (int)kf;
    if (k > t->n_sectors - 1)
        k = t->n_sectors - 1;
    if (c->sector >= 0 && k != c->sector)         /* _select */
        c->switches += 1;
    c->sector = k;
    c->K = t->K + (size_t)k * GS_NU * (size_t)t->nk;
    c->L = t->L + (size_t)k * GS_NX * (size_t)l_cols(t);
    centre = t->psi_star[k];
    c->psi_star = centre + GS_TWO_PI * py_round((psi - centre) / GS_TWO_PI);
}

/* ---- the controller ------------------------------------------------------------------ */

void gs_reset(gs_ctl_t *c, const gs_table_t *t)
{
    int i;
    c->t = t;
    /* scheduler.reset() */
    c->K = t->K_fixed;
    c->L = t->L_fixed;
    c->sector = -1;
    c->psi_star = NAN;
    c->switches = 0;
    for (i = 0; i < GS_NX; i++)
        c->x_hat[i] = 0.0;
    for (i = 0; i < GS_NY; i++)
        c->sigma[i] = 0.0;
    c->u[0] = t->g;
    c->u[1] = c->u[2] = c->u[3] = 0.0;
    for (i = 0; i < GS_NU; i++)
        c->saturated[i] = 0;
    for (i = 0; i < 4; i++)
        c->att[i] = 0.0;
    c->have_att = 0;
    c->have_ubuf = 0;
    c->have_rbuf = 0;
    c->initialised = 0;
    c->steps = 0;
    c->measurements = 0;
}

/* Controller._held_inputs: an input history of n_delay + 1 setpoints that hold the attitude
 * of x (profile model) */
static void held_inputs(const gs_table_t *t, const double *x, double ubuf[][GS_NU])
{
    int j;
    for (j = 0; j <= t->n_delay; j++) {
        ubuf[j][0] = t->g;
        ubuf[j][1] = x[3];
        ubuf[j][2] = x[4];
        ubuf[j][3] = x[5];
    }
}

void gs_reset_at(gs_ctl_t *c, const gs_table_t *t, const double x_hat0[GS_NX])
{
    int i;
    gs_reset(c, t);
    for (i = 0; i < GS_NX; i++)
        c->x_hat[i] = x_hat0[i];
    c->att[0] = x_hat0[3];
    c->att[1] = x_hat0[9];
    c->att[2] = x_hat0[4];
    c->att[3] = x_hat0[10];
    c->have_att = 1;
    if (t->model == GS_MODEL_PROFILE) {   /* Controller._fill_buffer */
        held_inputs(t, x_hat0, c->ubuf);
        c->have_ubuf = 1;
        for (i = 0; i < GS_NU; i++)
            c->u[i] = c->ubuf[0][i];
    }
    c->initialised = 1;
}

/* Controller._saturate: u1 and the box of section 6.4; the thesis model's tilt limit brakes
 * u2, u3 on att = (theta, theta', phi, phi'); the profile model's scales the tilt setpoint back
 * to max_tilt and keeps psi_sp within max_yaw_offset of the reference */
static void saturate(const gs_table_t *t, const double *u_raw, const double *u_ref,
                     const double *att, double *u)
{
    const double *lo = t->u_lo, *hi = t->u_hi;
    const double tilt = t->max_tilt, dt = t->dt;
    double v;
    int i;
    v = (lo[0] > u_raw[0]) ? lo[0] : u_raw[0];    /* min(max(v, l), h) */
    u[0] = (hi[0] < v) ? hi[0] : v;
    if (t->model == GS_MODEL_PROFILE) {
        double th = u_raw[1], ph = u_raw[2];
        const double n = hypot(th, ph), m = t->max_yaw_offset;
        double ps;
        if (n > tilt) {   /* |(theta, phi)| bounds the tilt */
            th = th * (tilt / n);
            ph = ph * (tilt / n);
        }
        v = (u_raw[3] > u_ref[3] - m) ? u_raw[3] : u_ref[3] - m;   /* min(max(., lo), hi) */
        ps = (v < u_ref[3] + m) ? v : u_ref[3] + m;
        u[1] = th;
        u[2] = ph;
        u[3] = ps;
        return;
    }
    if (isinf(tilt)) {
        for (i = 1; i < GS_NU; i++) {
            v = (lo[i] > u_raw[i]) ? lo[i] : u_raw[i];
            u[i] = (hi[i] < v) ? hi[i] : v;
        }
        return;
    }
    /* braking curve: the rate toward the limit may not exceed sqrt(2 a (tilt - angle)),
     * a = half the input limit, evaluated one step ahead */
    for (i = 0; i < 2; i++) {
        const double a2 = 2.0 * t->brake[i];
        const double ang = att[2 * i], rate = att[2 * i + 1];
        const double ahead = ang + rate * dt;
        double l = lo[1 + i], h = hi[1 + i], m, w, b;
        m = tilt - ahead;                         /* room to the upper limit */
        w = (m > 0.0) ? sqrt(a2 * m) : -sqrt(-a2 * m);
        b = (w - rate) / dt;
        if (b < h)
            h = (b > l) ? b : l;
        m = tilt + ahead;                         /* room to the lower limit */
        w = (m > 0.0) ? -sqrt(a2 * m) : sqrt(-a2 * m);
        b = (w - rate) / dt;
        if (b > l)
            l = (b < h) ? b : h;
        v = u_raw[1 + i];
        u[1 + i] = (v > h) ? h : (v < l) ? l : v;
    }
    v = (lo[3] > u_raw[3]) ? lo[3] : u_raw[3];
    u[3] = (hi[3] < v) ? hi[3] : v;
}

/* ProfileModel.u_ref: the attitude setpoint that realises a full reference of (4.4) */
static void profile_u_ref(const gs_table_t *t, const double *x_ref, const double *u_ref4,
                          double *out)
{
    const double *d = t->drag, *c = t->coef;
    int i;
    out[0] = u_ref4[0];
    for (i = 0; i < 3; i++) {
        const double a = x_ref[3 + i], ad = x_ref[9 + i];
        const double add = u_ref4[1 + i] - d[3 + i] * ad;
        out[1 + i] = a + (c[2 * i + 1] * ad + add) / c[2 * i];
    }
}

int gs_step(gs_ctl_t *c, const double *y, const double *r, int r_len, double u_out[GS_NU])
{
    const gs_table_t *t;
    double yl[GS_NX], x_hat[GS_NX], y_out[GS_NY], r_out[GS_NY], u_ref[GS_NU];
    double xi[GS_NX + GS_NY], u_raw[GS_NU], u[GS_NU], x_next[GS_NX], sigma[GS_NY];
    double d_sigma[GS_NY], att[4], psi, x_ctl[GS_NX], x_ref[GS_NX], u_send[GS_NU];
    double ubuf[GS_MAX_DELAY + 1][GS_NU], rbuf[GS_MAX_DELAY + 1][GS_NY];
    model_ctx mc;
    model_fn mf;
    const double *K;
    /* the schedule before this step's update (restored on a refusal) */
    const double *K0, *L0;
    int sector0;
    double psi_star0;
    long switches0;
    int saturated[GS_NU], any_sat, integrate, nk, ny, nd, prof, have_x_next, i, j;

    if (c == NULL || r == NULL || u_out == NULL || (r_len != GS_NY && r_len != GS_NR_FULL))
        return GS_E_ARG;
    t = c->t;
    nk = t->nk;
    ny = t->ny;
    prof = t->model == GS_MODEL_PROFILE;
    nd = prof ? t->n_delay : 0;
    if (ny != GS_NY && ny != GS_NX && !(prof && ny == GS_NY_MEAS))
        return GS_E_ARG;
    if (nd < 0 || nd > GS_MAX_DELAY)
        return GS_E_ARG;
    mf = table_model(t, &mc);
    /* validation: rl = self._vector(r, ...); yl = self._vector(y, ...) */
    if (!all_finite(r, r_len))
        return GS_E_NONFINITE;
    if (y != NULL) {
        if (!all_finite(y, ny))
            return GS_E_NONFINITE;
        for (i = 0; i < GS_NX; i++)
            yl[i] = (i < ny) ? y[i] : 0.0;
    } else if (!c->initialised) {
        return GS_E_NOINIT;
    }

    /* 1. measurement: unwrap yaw; initialise, replace (state feedback) or correct (2.4) */
    if (y != NULL) {
        const int iy = (ny == GS_NX || ny == GS_NY_MEAS) ? 5 : 3;
        if (c->initialised) {
            double psi_prev = c->x_hat[5];
            yl[iy] = psi_prev + gs_wrap_pi(yl[iy] - psi_prev);
        }
        if (ny == GS_NX) {
            for (i = 0; i < GS_NX; i++)
                x_hat[i] = yl[i];
        } else if (!c->initialised) {
            for (i = 0; i < GS_NX; i++)       /* x_hat = C.T @ y */
                x_hat[i] = 0.0;
            if (ny == GS_NY_MEAS) {
                for (i = 0; i < GS_NY_MEAS; i++)
                    x_hat[i] = yl[i];
            } else {
                x_hat[0] = yl[0];
                x_hat[1] = yl[1];
                x_hat[2] = yl[2];
                x_hat[5] = yl[3];
            }
        } else {
            const double *xl = c->x_hat;
            const double *L = c->L;           /* the L of the design active since last step */
            double innov[GS_NY_MEAS];
            if (ny == GS_NY_MEAS) {           /* (x, y, z, theta, phi, psi): the first six states */
                for (i = 0; i < GS_NY_MEAS; i++)
                    innov[i] = yl[i] - xl[i];
            } else {
                innov[0] = yl[0] - xl[0];
                innov[1] = yl[1] - xl[1];
                innov[2] = yl[2] - xl[2];
                innov[3] = yl[3] - xl[5];
            }
            for (i = 0; i < GS_NX; i++)       /* x_hat = x^- + L @ innov */
                x_hat[i] = xl[i] + dot(L + i * ny, innov, ny);
        }
        y_out[0] = yl[0];
        y_out[1] = yl[1];
        y_out[2] = yl[2];
        y_out[3] = yl[iy];
    } else {
        for (i = 0; i < GS_NX; i++)
            x_hat[i] = c->x_hat[i];
        y_out[0] = x_hat[0];
        y_out[1] = x_hat[1];
        y_out[2] = x_hat[2];
        y_out[3] = x_hat[5];
    }
    /* the tilt limit's attitude: the commanded one (output feedback), the measured one
     * (state feedback), from the estimate at the first step */
    if (c->have_att && ny != GS_NX) {
        for (i = 0; i < 4; i++)
            att[i] = c->att[i];
    } else {
        att[0] = x_hat[3];
        att[1] = x_hat[9];
        att[2] = x_hat[4];
        att[3] = x_hat[10];
    }
    /* profile model: the input history (the setpoint that holds the estimate's attitude) */
    if (prof) {
        if (c->have_ubuf) {
            for (j = 0; j <= nd; j++)
                for (i = 0; i < GS_NU; i++)
                    ubuf[j][i] = c->ubuf[j][i];
        } else {
            held_inputs(t, x_hat, ubuf);
        }
    }

    /* 2. schedule on the (corrected) yaw; a refusal below restores the schedule */
    psi = x_hat[5];
    K0 = c->K;
    L0 = c->L;
    sector0 = c->sector;
    psi_star0 = c->psi_star;
    switches0 = c->switches;
    gs_sector_update(c, psi);
    K = c->K;

    /* 3. profile model: predict the estimate over the delay with the inputs the vehicle will
     *    apply meanwhile (computed n_delay .. 1 steps ago); the first step is the observer's
     *    own prediction to the next sample */
    have_x_next = 0;
    for (i = 0; i < GS_NX; i++)
        x_ctl[i] = x_hat[i];
    if (prof) {
        double xs[GS_NX], tmp[GS_NX];
        for (i = 0; i < GS_NX; i++)
            xs[i] = x_hat[i];
        for (j = 1; j <= nd; j++) {
            rk4(mf, &mc, xs, ubuf[j], NULL, t->dt, tmp);
            for (i = 0; i < GS_NX; i++)
                xs[i] = tmp[i];
            if (j == 1) {
                for (i = 0; i < GS_NX; i++)
                    x_next[i] = xs[i];
                have_x_next = 1;
            }
        }
        if (nd)
            for (i = 0; i < GS_NX; i++)
                x_ctl[i] = xs[i];
    }

    /* 4. control law: xi = (x_ctl - x_ref, sigma), u = u_ref - K xi */
    if (r_len == GS_NY) {
        for (i = 0; i < GS_NY; i++)
            r_out[i] = r[i];
        u_ref[0] = t->g;                       /* model.u_ss(r[3]) */
        u_ref[1] = u_ref[2] = 0.0;
        u_ref[3] = prof ? r[3] : 0.0;
        for (i = 0; i < GS_NX; i++)
            xi[i] = x_ctl[i];
        xi[0] -= r[0];
        xi[1] -= r[1];
        xi[2] -= r[2];
        xi[5] = gs_wrap_pi(x_ctl[5] - r[3]);  /* shortest-way yaw error, any number of turns */
    } else {
        r_out[0] = r[0];
        r_out[1] = r[1];
        r_out[2] = r[2];
        r_out[3] = r[5];
        for (i = 0; i < GS_NX; i++)
            x_ref[i] = r[i];
        if (prof) {
            profile_u_ref(t, x_ref, r + GS_NX, u_ref);
            if (nd && !t->preview) {           /* the reference over the same horizon */
                double tmp[GS_NX];
                for (j = 0; j < nd; j++) {
                    rk4(mf, &mc, x_ref, u_ref, NULL, t->dt, tmp);
                    for (i = 0; i < GS_NX; i++)
                        x_ref[i] = tmp[i];
                }
                profile_u_ref(t, x_ref, r + GS_NX, u_ref);
            }
        } else {
            for (i = 0; i < GS_NU; i++)
                u_ref[i] = r[GS_NX + i];
        }
        for (i = 0; i < GS_NX; i++)
            xi[i] = x_ctl[i] - x_ref[i];
        xi[5] = gs_wrap_pi(x_ctl[5] - x_ref[5]);
    }
    for (i = 0; i < GS_NY; i++)
        xi[GS_NX + i] = c->sigma[i];
    for (i = 0; i < GS_NU; i++)
        u_raw[i] = u_ref[i] - dot(K + i * nk, xi, nk);
    saturate(t, u_raw, u_ref, att, u);
    if (!all_finite(u, GS_NU)) {
        c->K = K0;
        c->L = L0;
        c->sector = sector0;
        c->psi_star = psi_star0;
        c->switches = switches0;
        return GS_E_DIVERGED;
    }
    any_sat = 0;
    for (i = 0; i < GS_NU; i++) {
        saturated[i] = u[i] != u_raw[i];
        any_sat |= saturated[i];
    }

    /* 5. integrator sigma' = y - r with anti-windup by conditional integration: the step is
     *    skipped when it would drive a saturated input further into its limit. With preview
     *    the measurement is compared with the reference given n_delay steps ago:
     *    rbuf = (rbuf or [r_out] * n) + [r_out]; r_out, rbuf = rbuf[0], rbuf[1:] */
    if (prof && t->preview && nd) {
        for (j = 0; j < nd; j++)
            for (i = 0; i < GS_NY; i++)
                rbuf[j][i] = c->have_rbuf ? c->rbuf[j][i] : r_out[i];
        for (i = 0; i < GS_NY; i++)
            rbuf[nd][i] = r_out[i];
        for (i = 0; i < GS_NY; i++)
            r_out[i] = rbuf[0][i];
    }
    for (i = 0; i < GS_NY; i++)
        sigma[i] = c->sigma[i];
    if (nk == GS_NX + GS_NY) {
        const double dt = t->dt;
        d_sigma[0] = dt * (y_out[0] - r_out[0]);
        d_sigma[1] = dt * (y_out[1] - r_out[1]);
        d_sigma[2] = dt * (y_out[2] - r_out[2]);
        d_sigma[3] = dt * gs_wrap_pi(y_out[3] - r_out[3]);
        integrate = 1;
        if (any_sat) {
            for (i = 0; i < GS_NU; i++) {
                const double du = -dot(K + i * nk + GS_NX, d_sigma, GS_NY);
                if (saturated[i] && (u_raw[i] - u[i]) * du > 0.0)
                    integrate = 0;
            }
        }
        if (integrate)
            for (i = 0; i < GS_NY; i++)
                sigma[i] = sigma[i] + d_sigma[i];
    }

    /* 6. predict the estimate to the next step (RK4 of the model, ZOH of the input the vehicle
     *    applies during this step) and what to send now */
    if (prof) {
        if (!have_x_next)   /* no delay: the input applied is this step's */
            rk4(mf, &mc, x_hat, u, NULL, t->dt, x_next);
        for (j = 0; j < nd; j++)               /* ubuf = ubuf[1:] + [u] */
            for (i = 0; i < GS_NU; i++)
                ubuf[j][i] = ubuf[j + 1][i];
        for (i = 0; i < GS_NU; i++)
            ubuf[nd][i] = u[i];
        /* channel i is held back so that every channel reaches the vehicle n_delay late */
        for (i = 0; i < GS_NU; i++)
            u_send[i] = ubuf[nd - t->hold[i]][i];
    } else {
        rk4(mf, &mc, x_hat, u, NULL, t->dt, x_next);
        for (i = 0; i < GS_NU; i++)
            u_send[i] = u[i];
    }
    if (!all_finite(x_next, GS_NX)) {
        c->K = K0;
        c->L = L0;
        c->sector = sector0;
        c->psi_star = psi_star0;
        c->switches = switches0;
        return GS_E_DIVERGED_PRED;
    }
    if (!prof) {  /* the commanded attitude: integrate u2, u3, pull it toward the estimate */
        const double dt = t->dt, *d = t->drag;
        const double a_th = u[1] - d[3] * att[1], a_ph = u[2] - d[4] * att[3];
        const double k = dt / 2.0;            /* dt / _ATT_TAU */
        double a0 = att[0] + dt * (att[1] + 0.5 * dt * a_th);
        double a1 = att[1] + dt * a_th;
        double a2 = att[2] + dt * (att[3] + 0.5 * dt * a_ph);
        double a3 = att[3] + dt * a_ph;
        att[0] = a0 + k * (x_next[3] - a0);
        att[1] = a1 + k * (x_next[9] - a1);
        att[2] = a2 + k * (x_next[4] - a2);
        att[3] = a3 + k * (x_next[10] - a3);
    }

    /* commit */
    for (i = 0; i < GS_NX; i++)
        c->x_hat[i] = x_next[i];
    for (i = 0; i < GS_NY; i++)
        c->sigma[i] = sigma[i];
    if (!prof) {
        for (i = 0; i < 4; i++)
            c->att[i] = att[i];
        c->have_att = 1;
    } else {
        for (j = 0; j <= nd; j++)
            for (i = 0; i < GS_NU; i++)
                c->ubuf[j][i] = ubuf[j][i];
        c->have_ubuf = 1;
        if (t->preview && nd) {   /* rbuf[1:] */
            for (j = 0; j < nd; j++)
                for (i = 0; i < GS_NY; i++)
                    c->rbuf[j][i] = rbuf[j + 1][i];
            c->have_rbuf = 1;
        }
    }
    for (i = 0; i < GS_NU; i++) {
        c->u[i] = u_send[i];
        c->saturated[i] = saturated[i];
        u_out[i] = u_send[i];
    }
    c->initialised = 1;
    c->steps += 1;
    if (y != NULL)
        c->measurements += 1;
    return GS_OK;
}

void gs_step_batch(long n_runs, gs_ctl_t *c, const unsigned char *active, const double *y,
                   int y_len, const double *r, int r_len, double *u_out, int *rc, int *sector,
                   double *psi_star, unsigned char *saturated, double *x_hat)
{
    long k;
    int i;
    for (k = 0; k < n_runs; k++) {
        gs_ctl_t *ck = c + k;
        rc[k] = active[k] ? gs_step(ck, y + (long)y_len * k, r, r_len, u_out + GS_NU * k) : GS_OK;
        sector[k] = ck->sector;
        psi_star[k] = ck->psi_star;
        for (i = 0; i < GS_NU; i++)
            saturated[GS_NU * k + i] = (unsigned char)(ck->saturated[i] != 0);
        for (i = 0; i < GS_NX; i++)
            x_hat[GS_NX * k + i] = ck->x_hat[i];
    }
}
