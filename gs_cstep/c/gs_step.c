/*
 * gs_step.c - C99 port of gs_core/controller.py Controller.step (thesis model; output or state
 * feedback; sector or fixed scheduler; P/PI; tilt limit). See gs_step.h. Each block names the Python lines it mirrors; operation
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

/* ---- the model (gs_core/model.py _f and rk4_step) ---------------------------------- */

/* (4.4) with the consistent gravity term; w: external acceleration (3, world ENU) or NULL */
static void model_f(double g, const double *d, const double *x, const double *u, const double *w,
                    double *out)
{
    const double th = x[3], ph = x[4], ps = x[5];
    const double vx = x[6], vy = x[7], vz = x[8], thd = x[9], phd = x[10], psd = x[11];
    const double u1 = u[0], u2 = u[1], u3 = u[2], u4 = u[3];
    const double cth = cos(th), sth = sin(th);
    const double cph = cos(ph), sph = sin(ph);
    const double cps = cos(ps), sps = sin(ps);
    double ax = u1 * (cps * sth * cph + sps * sph) - d[0] * vx;
    double ay = u1 * (sps * sth * cph - cps * sph) - d[1] * vy;
    double az = u1 * (cth * cph) - g - d[2] * vz;   /* consistent gravity term */
    if (w != NULL) {
        ax += w[0];
        ay += w[1];
        az += w[2];
    }
    out[0] = vx;
    out[1] = vy;
    out[2] = vz;
    out[3] = thd;
    out[4] = phd;
    out[5] = psd;
    out[6] = ax;
    out[7] = ay;
    out[8] = az;
    out[9] = u2 - d[3] * thd;
    out[10] = u3 - d[4] * phd;
    out[11] = u4 - d[5] * psd;
}

/* gs_core.model.rk4_lists: one classical RK4 step, u (and w) held over h */
static void rk4(double g, const double *d, const double *x, const double *u, const double *w,
                double h, double *out)
{
    double k1[GS_NX], k2[GS_NX], k3[GS_NX], k4[GS_NX], xt[GS_NX];
    const double hh = 0.5 * h;
    double h6;
    int i;
    model_f(g, d, x, u, w, k1);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k1[i];
    model_f(g, d, xt, u, w, k2);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k2[i];
    model_f(g, d, xt, u, w, k3);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + h * k3[i];
    model_f(g, d, xt, u, w, k4);
    h6 = h / 6.0;
    for (i = 0; i < GS_NX; i++)
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

void gs_rk4_step(const gs_table_t *t, const double x[GS_NX], const double u[GS_NU], double h,
                 double out[GS_NX])
{
    rk4(t->g, t->drag, x, u, NULL, h, out);
}

void gs_rk4_steps(double g, const double drag[6], double x[GS_NX], const double u[GS_NU],
                  const double *w, double h, long n)
{
    double tmp[GS_NX];
    long k;
    int i;
    for (k = 0; k < n; k++) {
        rk4(g, drag, x, u, w, h, tmp);
        for (i = 0; i < GS_NX; i++)
            x[i] = tmp[i];
    }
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
    c->L = t->L + (size_t)k * GS_NX * GS_NY;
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
    c->initialised = 0;
    c->steps = 0;
    c->measurements = 0;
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
    c->initialised = 1;
}

/* Controller._saturate (thesis model): u1 and the box of section 6.4; the tilt limit brakes
 * u2, u3 on att = (theta, theta', phi, phi') */
static void saturate(const gs_table_t *t, const double *u_raw, const double *att, double *u)
{
    const double *lo = t->u_lo, *hi = t->u_hi;
    const double tilt = t->max_tilt, dt = t->dt;
    double v;
    int i;
    v = (lo[0] > u_raw[0]) ? lo[0] : u_raw[0];    /* min(max(v, l), h) */
    u[0] = (hi[0] < v) ? hi[0] : v;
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

int gs_step(gs_ctl_t *c, const double *y, const double *r, int r_len, double u_out[GS_NU])
{
    const gs_table_t *t;
    double yl[GS_NX], x_hat[GS_NX], y_out[GS_NY], r_out[GS_NY], u_ref[GS_NU];
    double xi[GS_NX + GS_NY], u_raw[GS_NU], u[GS_NU], x_next[GS_NX], sigma[GS_NY];
    double d_sigma[GS_NY], att[4], psi;
    const double *K;
    /* the schedule before this step's update (restored on a refusal) */
    const double *K0, *L0;
    int sector0;
    double psi_star0;
    long switches0;
    int saturated[GS_NU], any_sat, integrate, nk, ny, i;

    if (c == NULL || r == NULL || u_out == NULL || (r_len != GS_NY && r_len != GS_NR_FULL))
        return GS_E_ARG;
    t = c->t;
    nk = t->nk;
    ny = t->ny;
    if (ny != GS_NY && ny != GS_NX)
        return GS_E_ARG;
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
        const int iy = (ny == GS_NX) ? 5 : 3;
        if (c->initialised) {
            double psi_prev = c->x_hat[5];
            yl[iy] = psi_prev + gs_wrap_pi(yl[iy] - psi_prev);
        }
        if (ny == GS_NX) {
            for (i = 0; i < GS_NX; i++)
                x_hat[i] = yl[i];
        } else if (!c->initialised) {
            for (i = 0; i < GS_NX; i++)       /* x_hat = C_OUT.T @ y */
                x_hat[i] = 0.0;
            x_hat[0] = yl[0];
            x_hat[1] = yl[1];
            x_hat[2] = yl[2];
            x_hat[5] = yl[3];
        } else {
            const double *xl = c->x_hat;
            const double *L = c->L;           /* the L of the design active since last step */
            double innov[GS_NY];
            innov[0] = yl[0] - xl[0];
            innov[1] = yl[1] - xl[1];
            innov[2] = yl[2] - xl[2];
            innov[3] = yl[3] - xl[5];
            for (i = 0; i < GS_NX; i++)       /* x_hat = x^- + L @ innov */
                x_hat[i] = xl[i] + dot(L + i * GS_NY, innov, GS_NY);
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

    /* 2. schedule on the (corrected) yaw; a refusal below restores the schedule */
    psi = x_hat[5];
    K0 = c->K;
    L0 = c->L;
    sector0 = c->sector;
    psi_star0 = c->psi_star;
    switches0 = c->switches;
    gs_sector_update(c, psi);
    K = c->K;

    /* 3. control law: xi = (x^ - x_ref, sigma), u = u_ref - K xi */
    if (r_len == GS_NY) {
        for (i = 0; i < GS_NY; i++)
            r_out[i] = r[i];
        u_ref[0] = t->g;
        u_ref[1] = u_ref[2] = u_ref[3] = 0.0;
        for (i = 0; i < GS_NX; i++)
            xi[i] = x_hat[i];
        xi[0] -= r[0];
        xi[1] -= r[1];
        xi[2] -= r[2];
        xi[5] = gs_wrap_pi(psi - r[3]);    /* shortest-way yaw error, any number of turns */
    } else {
        r_out[0] = r[0];
        r_out[1] = r[1];
        r_out[2] = r[2];
        r_out[3] = r[5];
        for (i = 0; i < GS_NU; i++)
            u_ref[i] = r[GS_NX + i];
        for (i = 0; i < GS_NX; i++)
            xi[i] = x_hat[i] - r[i];
        xi[5] = gs_wrap_pi(psi - r[5]);
    }
    for (i = 0; i < GS_NY; i++)
        xi[GS_NX + i] = c->sigma[i];
    for (i = 0; i < GS_NU; i++)
        u_raw[i] = u_ref[i] - dot(K + i * nk, xi, nk);
    saturate(t, u_raw, att, u);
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

    /* 4. integrator sigma' = y - r with anti-windup by conditional integration: the step is
     *    skipped when it would drive a saturated input further into its limit */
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

    /* 5. predict the estimate to the next step (RK4 of (4.4), ZOH of u); the commanded
     *    attitude: integrate u2, u3 and pull it toward the estimate (time constant 2 s) */
    gs_rk4_step(t, x_hat, u, t->dt, x_next);
    if (!all_finite(x_next, GS_NX)) {
        c->K = K0;
        c->L = L0;
        c->sector = sector0;
        c->psi_star = psi_star0;
        c->switches = switches0;
        return GS_E_DIVERGED_PRED;
    }
    {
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
    for (i = 0; i < 4; i++)
        c->att[i] = att[i];
    c->have_att = 1;
    for (i = 0; i < GS_NU; i++) {
        c->u[i] = u[i];
        c->saturated[i] = saturated[i];
        u_out[i] = u[i];
    }
    c->initialised = 1;
    c->steps += 1;
    if (y != NULL)
        c->measurements += 1;
    return GS_OK;
}
