"""What ``gsq sweep`` writes from its rows: the table (CSV, one row per case), the heat maps of
success rate and RMSE over two parameters, and the worst cases with the command that
reproduces each.

Columns of the table, in this order: ``case`` (index in the spec's order), ``key`` (the case
hash), the swept parameters (spec order, then ``seed`` when the sweep draws it), ``engine``,
``error``, ``success`` (no error, not diverged, every ``[success]`` bound met), the metrics of
``gsq simulate`` (:func:`tools.sweep.row_of_metrics`, ``tilt_oscillation`` flattened into its
verdict and ``tilt_oscillation_<field>`` columns; one that repeats a swept parameter,
e.g. ``scheduler``, is that parameter's column) and ``command``. Floats are written with
``repr`` (they read back bit for bit); ``None`` is an empty field.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["records", "write_csv", "worst", "heatmaps", "success_of"]

_HEAD = ("case", "key")
_MID = ("engine", "error", "success")


def success_of(row: dict, bounds: dict) -> bool:
    """No error, not diverged, and every bound ``metric <= value`` met (a missing metric fails)."""
    if row.get("error") or row.get("diverged") is not False:
        return False
    for k, b in bounds.items():
        v = row.get(k)
        if v is None or not v <= b:
            return False
    return True


def records(spec, cases, rows: dict) -> tuple[list[str], list[dict]]:
    """(columns, one dict per case in case order) of the table (module docstring)."""
    params = list(spec.names)
    for c in cases:
        for k in c.params:
            if k not in params:
                params.append(k)
    metric_cols: list[str] = []
    recs = []
    for c in cases:
        row = rows[c.key]
        for k in row:
            if k not in _MID and k not in metric_cols and k not in params:
                metric_cols.append(k)
        rec = {"case": c.index, "key": c.key, **{k: c.params.get(k) for k in params}}
        rec.update(engine=row.get("engine"), error=row.get("error"),
                   success=success_of(row, spec.success))
        # a metric that repeats a swept parameter (scheduler, seed, ...) is the parameter's column
        rec.update({k: v for k, v in row.items() if k not in _MID and k not in params})
        rec["command"] = c.command
        recs.append(rec)
    cols = [*_HEAD, *params, *_MID, *metric_cols, "command"]
    return cols, recs


def _text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ",".join(_text(x) for x in v) + "]"
    return str(v)


def write_csv(path: str | Path, cols: list[str], recs: list[dict]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in recs:
            w.writerow([_text(r.get(c)) for c in cols])


def worst(recs: list[dict], n: int) -> list[dict]:
    """The ``n`` worst cases: errors, then diverged, then failed, then by RMSE (largest first)."""
    def badness(r):
        rm = r.get("rmse_pos_m")
        return (0 if r.get("error") else 1 if r.get("diverged") else 2 if not r["success"] else 3,
                -(rm if isinstance(rm, (int, float)) else math.inf), r["case"])

    return sorted(recs, key=badness)[:n]


def worst_markdown(recs: list[dict], n: int) -> str:
    lines = ["| case | success | rmse pos m | outcome | command |", "|---:|---|---:|---|---|"]
    for r in worst(recs, n):
        rm = r.get("rmse_pos_m")
        what = r.get("error") or r.get("diverged_reason") or ""
        lines.append(f"| {r['case']} | {'yes' if r['success'] else 'no'} | "
                     f"{'-' if rm is None else format(rm, '.4g')} | {what} | `{r['command']}` |")
    return "\n".join(lines) + "\n"


def _axis(values: list, bins: int):
    """(labels, index of each value) for one heat-map axis: the distinct values when there are
    at most ``bins`` of them (or they are not numbers), else ``bins`` equal-width bins."""
    distinct = sorted(set(values), key=lambda v: (isinstance(v, str), v if v is not None else 0))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in distinct)
    if len(distinct) <= bins or not numeric:
        pos = {v: i for i, v in enumerate(distinct)}
        return [_text(v) for v in distinct], [pos[v] for v in values]
    lo, hi = float(min(values)), float(max(values))
    edges = np.linspace(lo, hi, bins + 1)
    idx = [min(int(np.searchsorted(edges, v, side="right")) - 1, bins - 1) for v in values]
    labels = [f"{a:.3g}..{b:.3g}" for a, b in zip(edges[:-1], edges[1:])]
    return labels, idx


def heatmaps(recs: list[dict], x: str, y: str, bins: int, out_dir: str | Path) -> list[Path]:
    """``success_rate.png`` (fraction of successful runs per cell), ``rmse.png`` (median
    position RMSE of the runs that did not diverge) and ``oscillation.png`` (fraction of the
    runs with a ``tilt_oscillation`` verdict whose tilt command oscillates) over parameters
    ``x`` and ``y``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xl, xi = _axis([r.get(x) for r in recs], bins)
    yl, yi = _axis([r.get(y) for r in recs], bins)
    succ = np.full((len(yl), len(xl)), np.nan)
    rmse = np.full((len(yl), len(xl)), np.nan)
    osc = np.full((len(yl), len(xl)), np.nan)
    count = np.zeros((len(yl), len(xl)), dtype=int)
    cells: dict = {}
    for r, i, j in zip(recs, xi, yi):
        cells.setdefault((j, i), []).append(r)
    for (j, i), rs in cells.items():
        count[j, i] = len(rs)
        succ[j, i] = np.mean([r["success"] for r in rs])
        ok = [r["rmse_pos_m"] for r in rs if not r.get("diverged") and r.get("rmse_pos_m") is not None]
        if ok:
            rmse[j, i] = float(np.median(ok))
        verdicts = [r["tilt_oscillation"] for r in rs if r.get("tilt_oscillation") is not None]
        if verdicts:
            osc[j, i] = float(np.mean(verdicts))
    out = []
    for name, data, title, cmap in (
            ("success_rate.png", succ, "success rate", "RdYlGn"),
            ("rmse.png", rmse, "median position RMSE, m (runs that did not diverge)", "viridis"),
            ("oscillation.png", osc, "share of runs with a sustained tilt oscillation "
             "(runs with a verdict)", "RdYlGn_r")):
        fig, ax = plt.subplots(figsize=(max(5.0, 1.6 + 0.9 * len(xl)), max(3.0, 1.2 + 0.6 * len(yl))),
                               constrained_layout=True)
        kw = {} if name == "rmse.png" else {"vmin": 0.0, "vmax": 1.0}
        im = ax.imshow(data, origin="lower", cmap=cmap, aspect="auto", **kw)
        for (j, i), n in np.ndenumerate(count):
            if n:
                v = data[j, i]
                ax.text(i, j, f"{v:.3g}\n(n={n})" if math.isfinite(v) else f"-\n(n={n})",
                        ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(xl)), xl, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(yl)), yl, fontsize=7)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax)
        path = Path(out_dir) / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out.append(path)
    return out
