/*
 * gs_step.c - C99 port of gs_core/controller.py Controller.step (output feedback, sector
 * scheduler, P/PI). See gs_step.h. Each block names the Python lines it mirrors; operation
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

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* ---- the model (gs_core/model.py _f and rk4_step) ---------------------------------- */

static void model_f(const gs_table_t *t, const double *x, const double *u, double *out)
{
    const double th = x[3], ph = x[4], ps = x[5];
    const double vx = x[6], vy = x[7], vz = x[8], thd = x[9], phd = x[10], psd = x[11];
    const double u1 = u[0], u2 = u[1], u3 = u[2], u4 = u[3];
    const double *d = t->drag;
    const double cth = cos(th), sth = sin(th);
    const double cph = cos(ph), sph = sin(ph);
    const double cps = cos(ps), sps = sin(ps);
    out[0] = vx;
    out[1] = vy;
    out[2] = vz;
    out[3] = thd;
    out[4] = phd;
    out[5] = psd;
    out[6] = u1 * (cps * sth * cph + sps * sph) - d[0] * vx;
    out[7] = u1 * (sps * sth * cph - cps * sph) - d[1] * vy;
    out[8] = u1 * (cth * cph) - t->g - d[2] * vz;   /* consistent gravity term */
    out[9] = u2 - d[3] * thd;
    out[10] = u3 - d[4] * phd;
    out[11] = u4 - d[5] * psd;
}

void gs_rk4_step(const gs_table_t *t, const double x[GS_NX], const double u[GS_NU], double h,
                 double out[GS_NX])
{
    double k1[GS_NX], k2[GS_NX], k3[GS_NX], k4[GS_NX], xt[GS_NX];
    const double hh = 0.5 * h;
    double h6;
    int i;
    model_f(t, x, u, k1);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k1[i];
    model_f(t, xt, u, k2);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + hh * k2[i];
    model_f(t, xt, u, k3);
    for (i = 0; i < GS_NX; i++)
        xt[i] = x[i] + h * k3[i];
    model_f(t, xt, u, k4);
    h6 = h / 6.0;
    for (i = 0; i < GS_NX; i++)
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

/* ---- the sector scheduler (gs_core/schedule.py SectorScheduler) --------------------- */

void gs_sector_update(gs_ctl_t *c, double psi)
{
    const gs_table_t *t = c->t;
    int k;
    double kf, centre;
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
    c->initialised = 0;
    c->steps = 0;
    c->measurements = 0;
}

int gs_step(gs_ctl_t *c, const double *y, const double *r, int r_len, double u_out[GS_NU])
{
    const gs_table_t *t;
    double yl[GS_NY], x_hat[GS_NX], y_out[GS_NY], r_out[GS_NY], u_ref[GS_NU];
    double xi[GS_NX + GS_NY], u_raw[GS_NU], u[GS_NU], x_next[GS_NX], sigma[GS_NY];
    double d_sigma[GS_NY], psi;
    const double *K;
    int saturated[GS_NU], any_sat, integrate, nk, i, j;

    if (c == NULL || r == NULL || u_out == NULL || (r_len != GS_NY && r_len != GS_NR_FULL))
        return GS_E_ARG;
    t = c->t;
    nk = t->nk;
    /* validation: rl = self._vector(r, ...); yl = self._vector(y, ...) */
    if (!all_finite(r, r_len))
        return GS_E_NONFINITE;
    if (y != NULL) {
        if (!all_finite(y, GS_NY))
            return GS_E_NONFINITE;
        for (i = 0; i < GS_NY; i++)
            yl[i] = y[i];
    } else if (!c->initialised) {
        return GS_E_NOINIT;
    }

    /* 1. measurement: unwrap yaw; initialise or correct (5.4) */
    if (y != NULL) {
        if (c->initialised) {
            double psi_prev = c->x_hat[5];
            yl[3] = psi_prev + gs_wrap_pi(yl[3] - psi_prev);
        }
        if (!c->initialised) {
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
            for (i = 0; i < GS_NX; i++) {
                const double *Li = L + i * GS_NY;
                x_hat[i] = xl[i] + (Li[0] * innov[0] + Li[1] * innov[1] + Li[2] * innov[2]
                                    + Li[3] * innov[3]);
            }
        }
        for (i = 0; i < GS_NY; i++)
            y_out[i] = yl[i];
    } else {
        for (i = 0; i < GS_NX; i++)
            x_hat[i] = c->x_hat[i];
        y_out[0] = x_hat[0];
        y_out[1] = x_hat[1];
        y_out[2] = x_hat[2];
        y_out[3] = x_hat[5];
    }

    /* 2. schedule on the (corrected) yaw */
    psi = x_hat[5];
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
    any_sat = 0;
    for (i = 0; i < GS_NU; i++) {
        const double *Ki = K + i * nk;
        double s = 0.0, v, lo = t->u_lo[i], hi = t->u_hi[i];
        for (j = 0; j < nk; j++)
            s += Ki[j] * xi[j];
        u_raw[i] = u_ref[i] - s;
        v = (lo > u_raw[i]) ? lo : u_raw[i];   /* min(max(v, l), h) */
        v = (hi < v) ? hi : v;
        u[i] = v;
    }
    if (!all_finite(u, GS_NU))
        return GS_E_DIVERGED;
    for (i = 0; i < GS_NU; i++) {
        saturated[i] = u[i] != u_raw[i];
        any_sat |= saturated[i];
    }

    /* 4. integrator sigma' = y - r with anti-windup by conditional integration */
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
                const double *Ki = K + i * nk + GS_NX;
                double s = 0.0, du;
                for (j = 0; j < GS_NY; j++)
                    s += Ki[j] * d_sigma[j];
                du = -s;
                if (saturated[i] && ((u_raw[i] > t->u_hi[i] && du > 0.0)
                                     || (u_raw[i] < t->u_lo[i] && du < 0.0)))
                    integrate = 0;
            }
        }
        if (integrate)
            for (i = 0; i < GS_NY; i++)
                sigma[i] = sigma[i] + d_sigma[i];
    }

    /* 5. predict the estimate to the next step (RK4 of (4.4), ZOH of u) */
    gs_rk4_step(t, x_hat, u, t->dt, x_next);
    if (!all_finite(x_next, GS_NX))
        return GS_E_DIVERGED;

    /* commit */
    for (i = 0; i < GS_NX; i++)
        c->x_hat[i] = x_next[i];
    for (i = 0; i < GS_NY; i++)
        c->sigma[i] = sigma[i];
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
