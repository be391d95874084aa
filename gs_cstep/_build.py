"""cffi (API mode) build of the C step: the extension module ``gs_cstep._cstep``.

Run by setuptools at install time (``cffi_modules`` in setup.py; ``pip install -e .`` builds it
in place) and by :func:`build` for a manual rebuild. The declarations below are checked against
``c/gs_step.h`` by the C compiler when the module is built (a mismatch fails the build, it never
loads a wrong layout). Executed as a file by cffi, so it imports nothing of the project.
"""
from __future__ import annotations

import hashlib
import os

from cffi import FFI

_HERE = os.path.dirname(os.path.abspath(__file__))
_C = os.path.join(_HERE, "c")

#: the compiler flags of the exported step (docs/hil.md): no fused multiply-add
CFLAGS = ["-std=c99", "-O2", "-ffp-contract=off"]

CDEF = """
enum { GS_OK = 0, GS_E_ARG = 1, GS_E_NOINIT = 2, GS_E_NONFINITE = 3, GS_E_DIVERGED = 4,
       GS_E_DIVERGED_PRED = 5 };
enum { GS_SCHED_SECTOR = 0, GS_SCHED_FIXED = 1 };
enum { GS_MODEL_THESIS = 0, GS_MODEL_PROFILE = 1 };
#define GS_MAX_DELAY 64
typedef struct {
    int n_sectors; int nk; double dt; double g; double drag[6];
    double u_lo[4]; double u_hi[4]; double sector_width; double keep;
    const double *psi_star; const double *K; const double *L;
    const double *K_fixed; const double *L_fixed; const char *hash;
    int scheduler; int ny; double psi_fixed; double max_tilt; double brake[2];
    int model; double coef[6]; int n_delay; int hold[4]; int preview; double max_yaw_offset;
    double drag_quadratic;
} gs_table_t;
typedef struct {
    const gs_table_t *t;
    double x_hat[12]; double sigma[4]; double u[4]; int saturated[4]; int initialised;
    double att[4]; int have_att;
    int sector; double psi_star; long switches;
    const double *K; const double *L;
    long steps, measurements;
    double ubuf[65][4]; int have_ubuf;
    double rbuf[64][4]; int have_rbuf;
} gs_ctl_t;
void gs_reset(gs_ctl_t *c, const gs_table_t *t);
void gs_reset_at(gs_ctl_t *c, const gs_table_t *t, const double x_hat0[12]);
int gs_step(gs_ctl_t *c, const double *y, const double *r, int r_len, double u_out[4]);
double gs_wrap_pi(double a);
void gs_rk4_steps(double g, const double drag[6], double x[12], const double u[4],
                  const double *w, double h, long n);
void gs_rk4_steps_batch(long n_runs, const double *g, const double *drag, double *x,
                        const double *u, const double *w, double h, long n);
void gs_step_batch(long n_runs, gs_ctl_t *c, const unsigned char *active, const double *y,
                   int y_len, const double *r, int r_len, double *u_out, int *rc, int *sector,
                   double *psi_star, unsigned char *saturated, double *x_hat);
"""

#: the sources compiled in (their hash is compiled in too: gs_cstep.available() refuses a module
#: built from other sources than the ones beside it)
SOURCES = ("gs_step.c", "gs_step.h")


def source_hash(directory: str = _C) -> str:
    """sha256 of the C sources, in the order of SOURCES."""
    h = hashlib.sha256()
    for name in SOURCES:
        with open(os.path.join(directory, name), "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


ffibuilder = FFI()
ffibuilder.cdef(CDEF + "const char *gs_source_hash(void);\n")
ffibuilder.set_source(
    "gs_cstep._cstep",
    '#include "gs_step.h"\n'
    f'const char *gs_source_hash(void) {{ return "{source_hash()}"; }}\n',
    sources=[os.path.relpath(os.path.join(_C, "gs_step.c"))],
    include_dirs=[os.path.relpath(_C)],
    extra_compile_args=CFLAGS,
    libraries=["m"] if os.name == "posix" else [],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
