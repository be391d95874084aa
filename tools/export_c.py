"""Export a gain table for firmware: a C header and a JSON file with the sector tables.

``export_table(table, out_dir)`` writes

* ``gs_table.h``: dimensions, dt, params, limits, hysteresis, the model's delay and preview and
  the table hash as macros; ``static const double`` arrays GS_PSI_STAR[n], GS_K[n][4][nk],
  GS_L[n][12][ny], GS_K_FIXED[4][nk], GS_L_FIXED[12][ny] (ny = GS_TABLE_NY: 4, or 6 for a
  vehicle-profile table); and ``static const gs_table_t GS_TABLE`` for the C step
  (``gs_cstep/c/gs_step.c``, the one C step the runtime backend gs_cstep also compiles,
  copied beside it unless ``sources=False``);
* ``gs_table.json``: the same numbers and the table's whole metadata (for a profile table also
  its profile: name and parameters).

Tables of the thesis model (4.4) and of a vehicle profile (``gsq design --vehicle-profile``,
the profile model) export alike. GS_TABLE's values are computed by
:func:`gs_cstep.controller.table_fields`, the function the runtime backend
(:class:`gs_cstep.CController`) fills its struct with, so the exported header initialises the
same ``gs_table_t`` the backend builds for the same table and options. Every double is written
with Python's shortest round-trip repr, so C and JSON readers get the table's values bit for
bit. The exported table runs the ``sector`` scheduler with output feedback and the table's
limits (tilt limit included; for a profile table the attitude setpoint's tilt and yaw-offset
limits); ``preview`` (profile tables only) is the caller's choice to pass the reference
n_delay steps ahead (:class:`gs_core.controller.Controller`'s ``preview``). The export
refuses what the C step cannot run (:func:`gs_cstep.controller.unsupported`, e.g. a delay
beyond GS_MAX_DELAY steps) and a table the Python core would refuse for that use (a sector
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
#: 3: gs_table_t's profile-model fields, written as the thesis model's zeros; 4: profile tables
#: export: GS_TABLE's profile fields filled (GS_MODEL_PROFILE, coef, n_delay, hold, preview,
#: max_yaw_offset), the macros GS_TABLE_NY, GS_N_DELAY, GS_PREVIEW, GS_PREVIEW_S and, for a
#: profile table, GS_PROFILE_NAME; GS_L and GS_L_FIXED are [.][12][GS_TABLE_NY]; the JSON
#: gained ny, g, psi_fixed, model (kind, coef, delay steps, hold, preview) and profile; 5:
#: gs_table_t's drag_quadratic, the profile's quadratic drag, last, 0 for a linear profile and
#: the thesis model)
EXPORT_FORMAT = 5
#: the hand-written C step shipped with the project (gs_cstep's, the runtime backend's source)
_C_DIR = Path(__file__).resolve().parent.parent / "gs_cstep" / "c"
C_SOURCES = (_C_DIR / "gs_step.c", _C_DIR / "gs_step.h")


def _check(table: GainTable, force: bool, preview: bool):
    """The controller the exported step is (output feedback, sector scheduler, the table's
    limits), built and validated by gs_core, and its gs_table_t values
    (:func:`gs_cstep.controller.table_fields`)."""
    from gs_core.controller import Controller
    from gs_core.schedule import SectorScheduler
    from gs_cstep.controller import table_fields, unsupported

    why = unsupported(table, "output", "sector")
    if why:
        raise ValueError(f"cannot export this table: {why}")
    if preview and table.model_kind != "profile":
        raise ValueError("preview is for a vehicle-profile table (the reference given n_delay "
                         "steps ahead); the thesis model has no delay")
    sched = SectorScheduler(table)  # validates the hysteresis as the core does
    try:
        ctl = Controller(table, feedback="output", scheduler=sched, force=force, preview=preview)
    except ValueError as e:
        raise ValueError(f"{e} (the C step uses the sector scheduler)") from None
    return ctl, table_fields(ctl)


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


def _c_value(v) -> str:
    """A C initialiser of an int, a float or a list of them."""
    if isinstance(v, (list, tuple)):
        return "{" + ", ".join(_c_value(x) for x in v) + "}"
    if isinstance(v, bool) or not isinstance(v, (int, float)):  # pragma: no cover - table_fields
        raise TypeError(f"cannot write {v!r} as a C value")
    return str(v) if isinstance(v, int) else _f(v)


def _c_string(s: str) -> str:
    """A C string literal of s (printable ASCII as it is, everything else octal-escaped)."""
    out = []
    for b in s.encode("utf-8"):
        c = chr(b)
        out.append("\\" + c if c in '"\\' else c if 0x20 <= b < 0x7f and c != "?" else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def _comment(s: str) -> str:
    """s made safe inside a C block comment (one line, no comment end)."""
    return " ".join(s.split()).replace("*/", "* /")


def _model(ctl, fields: dict) -> dict:
    """The model section of gs_table.json."""
    m = {"kind": ctl.model.kind, "ny": fields["ny"], "coef": fields["coef"],
         "n_delay": fields["n_delay"], "hold": fields["hold"], "preview": bool(fields["preview"]),
         "max_yaw_offset": fields["max_yaw_offset"], "drag_quadratic": fields["drag_quadratic"]}
    if ctl.profile_model:
        m["delay_steps"] = [int(v) for v in ctl.model.delay_steps]
        m["preview_s"] = float(ctl.preview_s)
    return m


def json_data(table: GainTable, *, force: bool = False, source: str = "",
              preview: bool = False, checked=None) -> dict:
    """Everything ``gs_table.json`` holds (the header's data plus the table metadata).
    ``checked``: the controller and fields of ``_check(table, force, preview)`` when already
    built (:func:`export_table` builds them once for both files)."""
    ctl, c = _check(table, force, preview) if checked is None else checked
    prof = ctl.profile_model
    ny = c["ny"]
    return {
        "format": "gsq-gain-table-export",
        "format_version": EXPORT_FORMAT,
        "table_hash": table.content_hash,
        "source": source,
        "control": table.control,
        "feedback": "output",
        "scheduler": "sector",
        "n_sectors": c["n_sectors"],
        "nx": 12,
        "nk": c["nk"],
        "ny": ny,
        "dt": c["dt"],
        "rate_hz": 1.0 / c["dt"],
        "sector_width": c["sector_width"],
        "hysteresis": ctl.scheduler.hysteresis,
        "keep": c["keep"],
        "psi_fixed": c["psi_fixed"],
        "params": table.params.to_dict(),
        "g": c["g"],
        "drag": c["drag"],
        "limits": {"lower": c["u_lo"], "upper": c["u_hi"], **table.meta["limits"],
                   "max_tilt": c["max_tilt"] if math.isfinite(c["max_tilt"]) else None,
                   "brake": c["brake"]},
        "delta_crit": table.delta_crit,
        "model": _model(ctl, c),
        "profile": table.profile.to_dict() if prof else None,
        "layout": {
            "psi_star": "[n] sector centres (k + 1/2) 2 pi / n, rad",
            "K": "[n][4][nk] u = u_ref - K (x^ - x_ref, sigma); nk = 12 (P) or 16 (PI)",
            "L": f"[n][12][{ny}] current-estimator gain: x^ = x^- + L (y - C x^-)",
            "K_fixed": "[4][nk] design at psi_fixed, active before the first step",
            "L_fixed": f"[12][{ny}]",
            "state": "x, y, z, theta, phi, psi, xd, yd, zd, thetad, phid, psid (ENU/FLU, ZYX)",
            "measurement": "x, y, z, theta, phi, psi" if prof else "x, y, z, psi",
            "input": ("u1 thrust/mass m/s^2, theta_sp, phi_sp, psi_sp attitude setpoint rad "
                      "(psi_sp absolute)" if prof else
                      "u1 thrust/mass m/s^2, u2 pitch, u3 roll, u4 yaw angular acceleration rad/s^2"),
            "params": "the table's params; drag and g: the model's (profile model: with the "
                      "profile's linear drag in k1..k3)",
        },
        "psi_star": c["psi_star"].tolist(),
        "K": c["K"].tolist(),
        "L": c["L"].tolist(),
        "K_fixed": c["K_fixed"].tolist(),
        "L_fixed": c["L_fixed"].tolist(),
        "meta": table.meta,
    }


#: how gs_table.h initialises the GS_TABLE fields that have a macro or an array of their own
_BY_NAME = {"n_sectors": "GS_N_SECTORS", "nk": "GS_NK", "dt": "GS_DT",
            "sector_width": "GS_SECTOR_WIDTH", "keep": "GS_SECTOR_KEEP",
            "psi_star": "GS_PSI_STAR", "K": "&GS_K[0][0][0]", "L": "&GS_L[0][0][0]",
            "K_fixed": "&GS_K_FIXED[0][0]", "L_fixed": "&GS_L_FIXED[0][0]",
            "hash": "GS_TABLE_HASH", "ny": "GS_TABLE_NY", "n_delay": "GS_N_DELAY",
            "preview": "GS_PREVIEW"}


def header_text(table: GainTable, *, force: bool = False, source: str = "",
                preview: bool = False, checked=None) -> str:
    """The text of ``gs_table.h`` (``checked``: as :func:`json_data`)."""
    ctl, c = _check(table, force, preview) if checked is None else checked
    n = c["n_sectors"]
    lim = table.meta["limits"]
    h = table.content_hash
    lines = [
        "/*",
        " * gs_table.h - gain table for gs_step.c, written by `gsq export` -- do not edit.",
        f" * source: {_comment(source or '(in memory)')}",
        f" * table hash (sha256, gs_core.table.GainTable.content_hash): {h}",
        f" * control {table.control.upper()}, output feedback, sector scheduler: {n} sectors of "
        f"{c['sector_width']:.6g} rad, hysteresis {ctl.scheduler.hysteresis:g} rad, dt {c['dt']:g} s",
    ]
    if ctl.profile_model:
        prof = table.profile
        lines += [
            f" * vehicle profile {_comment(prof.name)} (the profile model): y = (x, y, z, theta, "
            "phi, psi), u = (u1, theta_sp, phi_sp, psi_sp);",
            f" * every channel delayed GS_N_DELAY = {c['n_delay']} steps (its own delay, steps: "
            f"{', '.join(str(v) for v in ctl.model.delay_steps)}; the rest held back);",
            " * preview " + ("on: pass the reference for t + GS_PREVIEW_S" if c["preview"] else
                             "off: the step predicts the reference over the delay itself"),
        ]
    lines += [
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
        f"#define GS_NK {c['nk']}",
        f"#define GS_TABLE_NY {c['ny']}",
        f"#define GS_CONTROL_PI {1 if table.control == 'pi' else 0}",
        f"#define GS_DT {_f(c['dt'])}",
        f"#define GS_RATE_HZ {_f(1.0 / c['dt'])}",
        f"#define GS_SECTOR_WIDTH {_f(c['sector_width'])}",
        f"#define GS_HYSTERESIS {_f(ctl.scheduler.hysteresis)}",
        f"#define GS_SECTOR_KEEP {_f(c['keep'])}",
        f"#define GS_DELTA_CRIT_OUTPUT {_f(table.delta_crit['output'])}",
        "",
        "/* the model: transport delay every channel is equalised to (steps of GS_DT), and",
        " * preview (1: gs_step's caller passes the reference GS_PREVIEW_S seconds ahead) */",
        f"#define GS_N_DELAY {c['n_delay']}",
        f"#define GS_PREVIEW {c['preview']}",
        f"#define GS_PREVIEW_S {_f(ctl.preview_s if ctl.profile_model else 0.0)}",
    ]
    if ctl.profile_model:
        lines.append(f"#define GS_PROFILE_NAME {_c_string(table.profile.name)}")
    lines += [
        "#if GS_N_DELAY > GS_MAX_DELAY",
        '#error "this table needs a longer input history than gs_step.h holds (GS_MAX_DELAY)"',
        "#endif",
        "",
        "/* physical parameters (gs_core.params.Params; the model's drag, with a vehicle",
        " * profile's linear drag, is GS_TABLE.drag) */",
    ]
    for k, v in table.params.to_dict().items():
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
        f"static const double GS_PSI_STAR[GS_N_SECTORS] = {_c_array(c['psi_star'])};",
        "",
        f"static const double GS_K[GS_N_SECTORS][4][GS_NK] = {_c_array(c['K'])};",
        "",
        f"static const double GS_L[GS_N_SECTORS][12][GS_TABLE_NY] = {_c_array(c['L'])};",
        "",
        f"static const double GS_K_FIXED[4][GS_NK] = {_c_array(c['K_fixed'])};",
        "",
        f"static const double GS_L_FIXED[12][GS_TABLE_NY] = {_c_array(c['L_fixed'])};",
        "",
        "/* gs_table_t in the field order of gs_step.h (gs_cstep.controller.table_fields) */",
        "static const gs_table_t GS_TABLE = {",
    ]
    for name, v in c.items():
        if name in _BY_NAME:
            init = _BY_NAME[name]
        elif name in ("scheduler", "model"):  # enum constants, by name
            init = v
        elif name == "max_tilt" and not math.isfinite(v):
            init = "GS_NO_TILT_LIMIT"
        else:
            init = _c_value(v)
        lines.append(f"    {init}, /* {name} */")
    lines += [
        "};",
        "",
        "#endif /* GS_TABLE_H */",
        "",
    ]
    return "\n".join(lines)


def export_table(table: GainTable, out_dir: str | Path, *, force: bool = False,
                 sources: bool = True, source: str = "", preview: bool = False) -> list[Path]:
    """Write ``gs_table.h`` and ``gs_table.json`` (and ``gs_step.c/.h``) into ``out_dir``.

    ``preview``: a profile table's step expects the reference n_delay steps ahead
    (:class:`gs_core.controller.Controller`'s ``preview``).

    Returns the paths written. Raises ``ValueError`` for a table the sector C step cannot run
    (see module docstring) and ``OSError`` if the directory cannot be written.
    """
    checked = _check(table, force, preview)
    header = header_text(table, source=source, checked=checked)
    data = json_data(table, source=source, checked=checked)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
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
