"""Export a gain table for firmware: a C header and a JSON file with the sector tables.

``export_table(table, out_dir)`` writes

* ``gs_table.h``: dimensions, dt, params, limits, hysteresis and the table hash as macros;
  ``static const double`` arrays GS_PSI_STAR[n], GS_K[n][4][nk], GS_L[n][12][4],
  GS_K_FIXED[4][nk], GS_L_FIXED[12][4]; and ``static const gs_table_t GS_TABLE`` for the C step
  (``gs_cstep/c/gs_step.c``, the one C step the runtime backend gs_cstep also compiles,
  copied beside it unless ``sources=False``);
* ``gs_table.json``: the same numbers and the table's whole metadata.

Every double is written with Python's shortest round-trip repr, so C and JSON readers get the
table's values bit for bit. The exported table runs the ``sector`` scheduler with output
feedback and the table's limits (tilt limit included); the export refuses a table the Python core would refuse for that use (a sector
schedule beyond delta_crit) unless ``force``.

Runtime module: numpy only (no scipy).
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from gs_core.table import GainTable

__all__ = ["export_table", "header_text", "json_data", "C_SOURCES", "EXPORT_FORMAT"]

#: version of the header/JSON layout (2: gs_table_t's controller options, the tilt limit;
#: 3: gs_table_t's profile-model fields, written as the thesis model's zeros)
EXPORT_FORMAT = 3
#: the hand-written C step shipped with the project (gs_cstep's, the runtime backend's source)
_C_DIR = Path(__file__).resolve().parent.parent / "gs_cstep" / "c"
C_SOURCES = (_C_DIR / "gs_step.c", _C_DIR / "gs_step.h")


def _check(table: GainTable, force: bool) -> dict:
    """The quantities the C step needs, computed exactly as gs_core does."""
    from gs_core.controller import Controller
    from gs_core.schedule import SectorScheduler

    if table.model_kind != "thesis":
        raise ValueError(f"gsq export writes tables of the thesis model (4.4) only; this table was "
                         f"designed for the vehicle profile {table.profile.name!r} (the C step runs "
                         f"it as gsq fly's backend, but its firmware header is not done)")
    sched = SectorScheduler(table)  # validates the hysteresis as the core does
    try:
        ctl = Controller(table, feedback="output", scheduler=sched, force=force)
    except ValueError as e:
        raise ValueError(f"{e} (the C step uses the sector scheduler)") from None
    p = table.params
    lim = ctl.limits
    return {
        "hysteresis": sched.hysteresis,
        "sector_width": table.sector_width,            # = SectorScheduler._width
        "keep": sched.worst_deviation,                 # = SectorScheduler._keep
        "drag": list(p.drag),
        "g": p.g,
        "u_lo": list(lim.lower),
        "u_hi": list(lim.upper),
        "max_tilt": lim.max_tilt,
        "brake": [0.5 * a for a in lim.u_ang_max[:2]],  # = Controller's tilt-limit braking
        "psi_fixed": float(table.meta.get("psi_fixed", 0.0)),
        "schedule_warning": ctl.schedule_warning,
    }


def _f(v: float) -> str:
    v = float(v)
    if not math.isfinite(v):  # pragma: no cover - GainTable refuses non-finite arrays
        raise ValueError(f"cannot export a non-finite value {v}")
    return repr(v)


def _c_array(a: np.ndarray, indent: int = 4) -> str:
    """Nested C initialiser of a float array."""
    if a.ndim == 1:
        return "{" + ", ".join(_f(v) for v in a.tolist()) + "}"
    pad = " " * indent
    inner = (",\n" + pad).join(_c_array(s, indent + 4) for s in a)
    return "{\n" + pad + inner + "\n" + " " * (indent - 4) + "}"


def json_data(table: GainTable, *, force: bool = False, source: str = "") -> dict:
    """Everything ``gs_table.json`` holds (the header's data plus the table metadata)."""
    c = _check(table, force)
    p = table.params
    return {
        "format": "gsq-gain-table-export",
        "format_version": EXPORT_FORMAT,
        "table_hash": table.content_hash,
        "source": source,
        "control": table.control,
        "feedback": "output",
        "scheduler": "sector",
        "n_sectors": table.n_sectors,
        "nx": 12,
        "nk": int(table.K.shape[2]),
        "dt": table.dt,
        "rate_hz": 1.0 / table.dt,
        "sector_width": c["sector_width"],
        "hysteresis": c["hysteresis"],
        "keep": c["keep"],
        "params": p.to_dict(),
        "drag": c["drag"],
        "limits": {"lower": c["u_lo"], "upper": c["u_hi"], **table.meta["limits"],
                   "max_tilt": c["max_tilt"] if math.isfinite(c["max_tilt"]) else None,
                   "brake": c["brake"]},
        "delta_crit": table.delta_crit,
        "layout": {
            "psi_star": "[n] sector centres (k + 1/2) 2 pi / n, rad",
            "K": "[n][4][nk] u = u_ref - K (x^ - x_ref, sigma); nk = 12 (P) or 16 (PI)",
            "L": "[n][12][4] current-estimator gain: x^ = x^- + L (y - C x^-)",
            "K_fixed": "[4][nk] design at psi_fixed, active before the first step",
            "L_fixed": "[12][4]",
            "state": "x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid, psid (ENU/FLU, ZYX)",
            "input": "u1 thrust/mass m/s^2, u2 pitch, u3 roll, u4 yaw angular acceleration rad/s^2",
        },
        "psi_star": table.psi_star.tolist(),
        "K": table.K.tolist(),
        "L": table.L.tolist(),
        "K_fixed": table.K_fixed.tolist(),
        "L_fixed": table.L_fixed.tolist(),
        "meta": table.meta,
    }


def header_text(table: GainTable, *, force: bool = False, source: str = "") -> str:
    """The text of ``gs_table.h``."""
    c = _check(table, force)
    p = table.params
    n, nk = table.n_sectors, int(table.K.shape[2])
    lim = table.meta["limits"]
    h = table.content_hash
    lines = [
        "/*",
        " * gs_table.h - gain table for gs_step.c, written by `gsq export` -- do not edit.",
        f" * source: {source or '(in memory)'}",
        f" * table hash (sha256, gs_core.table.GainTable.content_hash): {h}",
        f" * control {table.control.upper()}, output feedback, sector scheduler: {n} sectors of "
        f"{c['sector_width']:.6g} rad, hysteresis {c['hysteresis']:g} rad, dt {table.dt:g} s",
        " * Include in exactly one .c file (the arrays are static). Units SI, rad; frames",
        " * ENU/FLU; state and input order of gs_step.h.",
        " */",
        "#ifndef GS_TABLE_H",
        "#define GS_TABLE_H",
        "",
        '#include "gs_step.h"',
        "",
        f"#define GS_TABLE_FORMAT {EXPORT_FORMAT}",
        f'#define GS_TABLE_HASH "{h}"',
        f"#define GS_N_SECTORS {n}",
        f"#define GS_NK {nk}",
        f"#define GS_CONTROL_PI {1 if table.control == 'pi' else 0}",
        f"#define GS_DT {_f(table.dt)}",
        f"#define GS_RATE_HZ {_f(1.0 / table.dt)}",
        f"#define GS_SECTOR_WIDTH {_f(c['sector_width'])}",
        f"#define GS_HYSTERESIS {_f(c['hysteresis'])}",
        f"#define GS_SECTOR_KEEP {_f(c['keep'])}",
        f"#define GS_DELTA_CRIT_OUTPUT {_f(table.delta_crit['output'])}",
        "",
        "/* physical parameters (gs_core.params.Params) */",
    ]
    for k, v in p.to_dict().items():
        lines.append(f"#define GS_PARAM_{k.upper()} {_f(v)}")
    lines += [
        "",
        "/* input limits (gs_core.config.Limits) */",
        f"#define GS_LIMIT_U1_MIN {_f(lim['u1_min'])}",
        f"#define GS_LIMIT_U1_MAX {_f(lim['u1_max'])}",
    ]
    for i, name in enumerate(("U2", "U3", "U4")):
        lines.append(f"#define GS_LIMIT_{name}_MAX {_f(lim['u_ang_max'][i])}")
    lines += [
        "",
        f"static const double GS_PSI_STAR[GS_N_SECTORS] = {_c_array(table.psi_star)};",
        "",
        f"static const double GS_K[GS_N_SECTORS][4][GS_NK] = {_c_array(table.K)};",
        "",
        f"static const double GS_L[GS_N_SECTORS][12][4] = {_c_array(table.L)};",
        "",
        f"static const double GS_K_FIXED[4][GS_NK] = {_c_array(table.K_fixed)};",
        "",
        f"static const double GS_L_FIXED[12][4] = {_c_array(table.L_fixed)};",
        "",
        "static const gs_table_t GS_TABLE = {",
        "    GS_N_SECTORS, /* n_sectors */",
        "    GS_NK,        /* nk */",
        "    GS_DT,        /* dt */",
        f"    {_f(c['g'])}, /* g */",
        "    {" + ", ".join(_f(v) for v in c["drag"]) + "}, /* drag */",
        "    {" + ", ".join(_f(v) for v in c["u_lo"]) + "}, /* u_lo */",
        "    {" + ", ".join(_f(v) for v in c["u_hi"]) + "}, /* u_hi */",
        "    GS_SECTOR_WIDTH,",
        "    GS_SECTOR_KEEP,",
        "    GS_PSI_STAR,",
        "    &GS_K[0][0][0],",
        "    &GS_L[0][0][0],",
        "    &GS_K_FIXED[0][0],",
        "    &GS_L_FIXED[0][0],",
        "    GS_TABLE_HASH,",
        "    GS_SCHED_SECTOR, /* scheduler */",
        "    4,            /* ny: output feedback */",
        f"    {_f(c['psi_fixed'])}, /* psi_fixed */",
        f"    {_f(c['max_tilt']) if math.isfinite(c['max_tilt']) else 'GS_NO_TILT_LIMIT'}, /* max_tilt */",
        "    {" + ", ".join(_f(v) for v in c["brake"]) + "}, /* brake */",
        "    GS_MODEL_THESIS, /* model */",
        "    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}, /* coef: the profile model's only */",
        "    0,            /* n_delay */",
        "    {0, 0, 0, 0}, /* hold */",
        "    0,            /* preview */",
        "    0.0,          /* max_yaw_offset */",
        "};",
        "",
        "#endif /* GS_TABLE_H */",
        "",
    ]
    return "\n".join(lines)


def export_table(table: GainTable, out_dir: str | Path, *, force: bool = False,
                 sources: bool = True, source: str = "") -> list[Path]:
    """Write ``gs_table.h`` and ``gs_table.json`` (and ``gs_step.c/.h``) into ``out_dir``.

    Returns the paths written. Raises ``ValueError`` for a table the sector C step cannot run
    (see module docstring) and ``OSError`` if the directory cannot be written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header = header_text(table, force=force, source=source)
    data = json_data(table, force=force, source=source)
    written = []
    p = out / "gs_table.h"
    p.write_text(header, encoding="utf-8")
    written.append(p)
    p = out / "gs_table.json"
    p.write_text(json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")
    written.append(p)
    if sources:
        missing = [s for s in C_SOURCES if not s.exists()]
        if missing:
            raise ValueError(f"the C sources are not installed here ({missing[0]}); "
                             "use --no-sources or a source checkout")
        for s in C_SOURCES:
            dst = out / s.name
            shutil.copyfile(s, dst)
            written.append(dst)
    return written
