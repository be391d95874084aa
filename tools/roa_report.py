"""The region-of-attraction report of ``gsq design --roa`` (docs/roa.md): the certified
estimates of :mod:`gs_core.roa`, optionally the sampled one of :mod:`tools.roa_sample`, their
comparison (the certified set must lie inside the sampled one), text, JSON and a plot."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["build_report", "format_report", "plot_report", "certified_curves", "slice_ellipse",
           "zoom_limits", "SLICES", "CERTIFIED"]

#: the 2-D slices of the plot (others zero, sigma = 0)
SLICES = (("x", "vx"), ("theta", "thetad"), ("x", "psi"))
_UNITS = {"x": "m", "y": "m", "z": "m", "theta": "rad", "phi": "rad", "psi": "rad",
          "vx": "m/s", "vy": "m/s", "vz": "m/s", "thetad": "rad/s", "phid": "rad/s",
          "psid": "rad/s"}
_SHOWN = ("x", "z", "theta", "psi", "vx", "vz", "thetad", "psid")


def build_report(table, *, sample: bool = False, workers: int = 1, table_path=None,
                 duration: float = 20.0, plot_rays: int = 0, at: str = "centre",
                 n_grid_output: int = 7, switched_output=None) -> dict:
    """The report as a JSON-able dict; ``sample`` adds the sampled estimates (state feedback,
    and output feedback with the observer) and the containment checks; ``plot_rays`` > 0 also
    bisects that many rays per plot slice (:data:`SLICES`, state feedback).
    ``n_grid_output``: yaw samples of the switched output-feedback SDP (``switched_roa``'s
    ``n_grid``; verified on 3 n_grid_output - 2). ``switched_output``: that SDP's result
    (``switched_roa(table, 0, n_grid=n_grid_output, feedback="output")``) when the caller has
    it already (it takes tens of seconds); None: solved here.

    The certified output-feedback estimates of sector 1 are always in the report: frozen
    (:func:`gs_core.roa.output_roa`, ``"output"``) and switched
    (:func:`gs_core.roa.switched_roa` with ``feedback="output"``, ``"output_switched"``; c = 0
    with its note when no common Lyapunov function is verified).

    ``at``: the hover yaw of the comparison: ``"centre"`` (psi*_1) or ``"edge"`` (just inside
    sector 1's upper edge, the largest frozen deviation psi_tol / 2 of (6.1)). At the edge
    the frozen estimate is that of the plant linearised there under sector 1's gain, and the
    switched ones keep the yaw within the hysteresis h past the edge (the band they were
    certified on): c = min(c, h^2 / (y P^-1 y')) over their yaw rows y (the plant's yaw; with
    output feedback also the corrected estimate's).
    """
    from gs_core import roa
    from gs_core.model import IPSI

    from tools import roa_sample

    if at not in ("centre", "edge"):
        raise ValueError(f"at must be 'centre' or 'edge', got {at!r}")
    cert = roa.table_roa(table)
    h = float(table.meta.get("schedule", {}).get("hysteresis", 0.0))
    fro, sw = cert["frozen"], cert["switched"]
    psi_ref = float(table.psi_star[0])
    if at == "edge":
        off = 0.5 * table.sector_width - 1e-6
        psi_ref += off
        fro = [roa.frozen_roa(table, r.k, r.psi_star + off) for r in fro]

    def at_edge(s):
        if s.c <= 0 or at != "edge":
            return s
        Pi = np.linalg.inv(s.P)
        rows = s.yaw if s.yaw is not None else np.eye(s.P.shape[0])[[IPSI]]
        c = min(s.c, h * h / max(float(y @ Pi @ y) for y in rows)) if h > 0 else 0.0
        return roa.SectorROA(s.k, s.psi_star, s.kind, s.P, c, s.rate_box,
                             s.binding if c == s.c else "yaw band (edge)", s.note, s.init,
                             s.yaw)

    sw = [at_edge(s) for s in sw]
    out = roa.output_roa(table, 0, psi_ref if at == "edge" else None)
    if switched_output is None:
        switched_output = roa.switched_roa(table, 0, n_grid=n_grid_output, feedback="output")
    out_sw = at_edge(switched_output)
    rep = {
        "feedback": "state", "control": table.control, "sector_width": table.sector_width,
        "n_sectors": table.n_sectors, "hysteresis": h,
        "yaw_band": 0.5 * table.sector_width + h,
        "yaw_symmetric": bool(table.meta.get("yaw_symmetric", False)),
        "frozen": [r.to_dict() for r in fro], "switched": [r.to_dict() for r in sw],
        "frozen_c_min": min(r.c for r in fro), "switched_c_min": min(r.c for r in sw),
        "at": at, "psi_ref": psi_ref, "output": out.to_dict(),
        "output_switched": out_sw.to_dict(),
    }
    # for the plot, not in the JSON: V of the plant's initial error d as d' X d (sigma = 0;
    # output feedback: the estimate from the first measurement), per certified set
    rep["_P"] = {"frozen": fro[0].x_block, "switched": sw[0].x_block,
                 "output": out.x_block, "output_switched": out_sw.x_block}
    if not sample:
        return rep
    kw = dict(psi_ref=psi_ref, duration=duration)
    res = roa_sample.sample_roa(table, workers=workers, table_path=table_path, **kw)
    rows = []
    for r in res:
        d = np.asarray(r.d)
        cf, cs = fro[0].along(d), sw[0].along(d)
        rows.append({**r.to_dict(), "certified_frozen": cf, "certified_switched": cs,
                     "inside": bool(max(cf, cs) <= r.s)})
    res_o = roa_sample.sample_roa(table, workers=workers, table_path=table_path,
                                  feedback="output", **kw)
    rows_o = []
    for r in res_o:
        d = np.asarray(r.d)
        co, cos = out.along(d), out_sw.along(d)
        rows_o.append({**r.to_dict(), "certified_output": co, "certified_output_switched": cos,
                       "inside": bool(max(co, cos) <= r.s)})
    rep["sampled"] = {"psi_ref": psi_ref, "duration": duration, "directions": rows,
                      "runs": sum(r.runs for r in res) + sum(r.runs for r in res_o),
                      "certified_inside_sampled": all(x["inside"] for x in rows),
                      "output": {"directions": rows_o,
                                 "certified_inside_sampled": all(x["inside"] for x in rows_o)}}
    if plot_rays > 0:
        scale = {r.name: r.s for r in res}
        rays = {}
        for a_name, b_name in SLICES:
            sa, sb = scale.get(a_name) or 1.0, scale.get(b_name) or 1.0
            dirs = {}
            for j in range(plot_rays):
                ang = 2.0 * math.pi * j / plot_rays
                dirs[f"{a_name}/{b_name}/{j}"] = roa_sample.direction(
                    **{a_name: math.cos(ang) * sa, b_name: math.sin(ang) * sb})
            got = roa_sample.sample_roa(table, dirs, workers=workers, table_path=table_path,
                                        s0=0.25, n_bisect=5, s_max=4.0, **kw)
            rays[f"{a_name}/{b_name}"] = [g.to_dict() for g in got]
        rep["sampled"]["rays"] = rays
        rep["sampled"]["runs"] += sum(g["runs"] for v in rays.values() for g in v)
    return rep


def _fmt_bounds(b: dict) -> str:
    return ", ".join(f"{n} {b[n]['along']:.3g} {_UNITS[n]}" for n in _SHOWN)


def _limit(r: dict) -> str:
    """Where a sampled direction's bisection stopped."""
    return (f"fails at {r['s_fail']:.4g} ({r['fail_reason']})" if r["s_fail"] is not None
            else "no failure up to the search's end")


def format_report(rep: dict) -> list[str]:
    """The lines ``gsq design --roa`` prints."""
    f0, s0 = rep["frozen"][0], rep["switched"][0]
    sym = "every sector the same up to the yaw rotation T(psi*)" if rep["yaw_symmetric"] \
        else "sector 1 shown; minimum c over the sectors given"
    where = "the centre psi*_1" if rep["at"] == "centre" else \
        f"sector 1's edge, psi = {rep['psi_ref']:.4f} rad"
    lines = [
        f"region of attraction (certified: level sets of V = z'Pz of the linearised discrete "
        f"loop that stay unsaturated; state feedback, sigma = 0; hover at {where}; {sym}):",
    ]
    if f0["c"] > 0:
        lines.append(
            f"  frozen   sector 1: c = {f0['c']:.4g} (binding {f0['binding']}; min over sectors "
            f"{rep['frozen_c_min']:.4g}); largest error along each axis: "
            f"{_fmt_bounds(f0['bounds'])}")
    else:
        lines.append(f"  frozen   sector 1: none: {f0['note']}")
    if s0["c"] > 0:
        lines.append(
            f"  switched (yaw free in psi*_k +- {rep['yaw_band']:.3f} rad, the neighbours' gains): "
            f"c = {s0['c']:.4g} (binding {s0['binding']}; {s0['note']}); {_fmt_bounds(s0['bounds'])}")
    else:
        lines.append(f"  switched (yaw free in psi*_k +- {rep['yaw_band']:.3f} rad): none "
                     f"certified: {s0['note']}")
    o = rep.get("output")
    if o:
        lines.append(
            "  output feedback (observer, estimate from the first measurement; frozen, sector 1): "
            + (f"c = {o['c']:.4g} (binding {o['binding']}); {_fmt_bounds(o['bounds'])}" if o["c"] > 0
               else f"none: {o['note']}"))
    o = rep.get("output_switched")
    if o:
        lines.append(
            f"  output feedback, switched (yaw free in psi*_k +- {rep['yaw_band']:.3f} rad, the "
            f"neighbours' K and L): "
            + (f"c = {o['c']:.4g} (binding {o['binding']}; {o['note']}); "
               f"{_fmt_bounds(o['bounds'])}" if o["c"] > 0
               else f"none certified: {o['note']}"))
    smp = rep.get("sampled")
    if smp:
        lines.append(f"  sampled (nonlinear plant, saturated, hover at psi = "
                     f"{smp['psi_ref']:.4f} rad, converged within {smp['duration']:g} s; "
                     f"{smp['runs']} runs):")
        for r in smp["directions"]:
            lines.append(f"    {r['name']:>8}: {r['s']:.4g} ({_limit(r)}); certified frozen "
                         f"{r['certified_frozen']:.3g}, switched {r['certified_switched']:.3g}"
                         f"{'' if r['inside'] else '  NOT INSIDE'}")
        lines.append("  certified inside sampled: "
                     + ("yes, along every direction" if smp["certified_inside_sampled"]
                        else "NO (see the directions marked)"))
        so = smp.get("output")
        if so:
            lines.append("  sampled with output feedback (the observer; same runs otherwise):")
            for r in so["directions"]:
                lines.append(f"    {r['name']:>8}: {r['s']:.4g} ({_limit(r)}); certified output "
                             f"frozen {r['certified_output']:.3g}, switched "
                             f"{r.get('certified_output_switched', 0.0):.3g}"
                             f"{'' if r['inside'] else '  NOT INSIDE'}")
            lines.append("  certified output feedback inside sampled output feedback: "
                         + ("yes, along every direction" if so["certified_inside_sampled"]
                            else "NO (see the directions marked)"))
    return lines


def json_ready(rep: dict) -> dict:
    """The report without its matrices, for JSON and the table's metadata."""
    return {k: v for k, v in rep.items() if not k.startswith("_")}


#: the certified sets of the plot: report key, legend label, matplotlib style
CERTIFIED = (("frozen", "certified, state feedback, frozen", "C0-"),
             ("switched", "certified, state feedback, switched", "C2--"),
             ("output", "certified, output feedback, frozen", "C1-."),
             ("output_switched", "certified, output feedback, switched", "C4:"))


def _entry(rep: dict, key: str) -> dict | None:
    """The report's sector-1 entry of a certified set (``None`` when absent)."""
    e = rep.get(key)
    return e[0] if isinstance(e, list) else e


def slice_ellipse(X: np.ndarray, c: float, ia: int, ib: int, n: int = 361) -> np.ndarray:
    """The boundary of {d : d' X d <= c} in the slice of the plant states ``ia``, ``ib``
    (every other component of d zero).

    Parameters
    ----------
    X : ndarray, shape (12, 12)
        V of the plant's initial error (``SectorROA.x_block``), symmetric positive definite.
    c : float
        The level, > 0.
    ia, ib : int
        Distinct state indices (:data:`gs_core.roa.STATE_NAMES`).
    n : int
        Points on the closed curve (>= 3).

    Returns
    -------
    ndarray, shape (2, n)
        The curve in the units of the two states (m, rad, m/s, rad/s).
    """
    X = np.asarray(X, dtype=float)
    if X.shape != (12, 12) or not np.all(np.isfinite(X)):
        raise ValueError(f"X must be a finite (12, 12) matrix, got shape {X.shape}")
    if not (math.isfinite(c) and c > 0.0):
        raise ValueError(f"c must be finite and > 0, got {c!r}")
    if not (0 <= ia < 12 and 0 <= ib < 12 and ia != ib):
        raise ValueError(f"ia, ib must be distinct state indices in [0, 12), got {ia}, {ib}")
    if n < 3:
        raise ValueError(f"n must be >= 3, got {n}")
    S = X[np.ix_([ia, ib], [ia, ib])]
    try:
        L = np.linalg.cholesky(np.linalg.inv(0.5 * (S + S.T)))
    except np.linalg.LinAlgError:
        raise ValueError("X's slice must be positive definite") from None
    ang = np.linspace(0.0, 2.0 * math.pi, n)
    return L @ np.vstack([np.cos(ang), np.sin(ang)]) * math.sqrt(c)


def certified_curves(rep: dict) -> dict:
    """The certified ellipses the plot draws, per slice of :data:`SLICES`.

    Returns
    -------
    dict
        ``{"a/b": [(key, label, style, pts (2, n)), ...]}``: one entry per set of
        :data:`CERTIFIED` that the report has with c > 0 (state and output feedback, frozen
        and switched; sector 1, hover as the report's ``at``).
    """
    from gs_core.roa import STATE_NAMES

    idx = {n: i for i, n in enumerate(STATE_NAMES)}
    mats = rep.get("_P", {})
    out = {}
    for a, b in SLICES:
        curves = []
        for key, label, style in CERTIFIED:
            e = _entry(rep, key)
            if e is None or e["c"] <= 0 or key not in mats:
                continue
            curves.append((key, label, style,
                           slice_ellipse(mats[key], float(e["c"]), idx[a], idx[b])))
        out[f"{a}/{b}"] = curves
    return out


def zoom_limits(curves, margin: float = 1.25) -> tuple[float, float]:
    """The zoomed row's half-widths of one slice, (first axis, second axis): ``margin`` times
    the largest extent of the certified curves along each axis on its own (axes in their own
    units, so a set far longer along one error than the other is not drawn flat); (1, 1)
    without curves."""
    if not curves:
        return 1.0, 1.0
    ext = np.max([np.abs(np.asarray(p, dtype=float)).max(axis=1) for p in curves], axis=0)
    ext = np.where(ext > 0, ext, 1.0)
    return float(margin * ext[0]), float(margin * ext[1])


def plot_report(rep: dict, path: str) -> dict:
    """Certified ellipses (state and output feedback, frozen and switched: :data:`CERTIFIED`)
    against the sampled boundary (state feedback) in :data:`SLICES`: top row at the sampled
    scale, middle row zoomed to the certified sets, bottom row zoomed to the output-feedback
    ones (far smaller along some axes, e.g. 0.002 against 0.3-0.5 rad/s of pitch rate at π/6,
    so flat in the middle row).

    Returns
    -------
    dict
        What was drawn: ``{"a/b": {label: pts (2, n)}}`` per slice (the certified curves and,
        with rays in the report, ``"sampled boundary"``), the legend labels of every row.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gs_core.roa import STATE_NAMES

    idx = {n: i for i, n in enumerate(STATE_NAMES)}
    fig, axes = plt.subplots(3, len(SLICES), figsize=(4.6 * len(SLICES), 12.6))
    smp = rep.get("sampled") or {}
    curves = certified_curves(rep)
    drawn = {}
    for j, (a, b) in enumerate(SLICES):
        ia, ib = idx[a], idx[b]
        here = curves[f"{a}/{b}"]
        drawn[f"{a}/{b}"] = {label: pts for _, label, _, pts in here}
        for row in (0, 1, 2):
            ax = axes[row, j]
            shown = [c for c in here if row < 2 or c[0].startswith("output")]
            for _, label, style, pts in shown:
                ax.plot(pts[0], pts[1], style, label=label)
            rays = smp.get("rays", {}).get(f"{a}/{b}") if row < 2 else None
            if rays:
                pts = np.array([[r["s"] * r["d"][ia], r["s"] * r["d"][ib]] for r in rays])
                pts = np.vstack([pts, pts[:1]])
                ax.plot(pts[:, 0], pts[:, 1], "C3o-", ms=3, label="sampled boundary")
                drawn[f"{a}/{b}"]["sampled boundary"] = pts.T
            if row > 0:
                xm, ym = zoom_limits([pts for *_, pts in shown])
                ax.set_xlim(-xm, xm)
                ax.set_ylim(-ym, ym)
                what = "certified sets" if row == 1 else "output-feedback certified sets"
                ax.set_title(f"zoom: {what} ({a}, {b})", fontsize=9)
            else:
                ax.set_title(f"slice ({a}, {b}), other errors zero", fontsize=9)
            ax.set_xlabel(f"{a} error [{_UNITS[a]}]")
            ax.set_ylabel(f"{b} error [{_UNITS[b]}]")
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"region of attraction, sector width {rep['sector_width']:.4f} rad, "
                 f"{rep['control'].upper()}; certified: state and output feedback (the "
                 f"estimate from the first measurement); sampled: state feedback", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn
