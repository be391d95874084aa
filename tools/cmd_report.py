"""``gsq report``: regenerate the results page that reproduces the thesis' chapter 5.

Runs the offline simulation (``sim.closed_loop.simulate``, plant RK4 at 1 kHz, core at 100 Hz,
the thesis' Appendix A parameters and Q = diag(10, 10, 10, 1, 1, 10, 1...), R = 0.001 I unless
a row says otherwise) for every case of chapter 5 plus our continuous schedulers and the
feedforward, and writes ``OUT/README.md`` (tables side by side with what the thesis reports) and
one PNG per figure group. Deterministic: the same code gives the same page.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

PI = math.pi


@dataclass(frozen=True)
class Case:
    key: str
    scenario: str
    scheduler: str = "sector"
    control: str = "p"
    feedback: str = "state"
    psi_tol: float = PI / 6
    wu: float = 0.001
    w_sigma: float = 1.0
    feedforward: bool = False
    x_hat_error: tuple | None = None
    over: tuple = ()
    force: bool = False
    plot: str = ""


#: the sections of the page: (title, thesis says, cases, columns)
ERR = (0.5, 0.5, 0.5, 0, 0, 0.2, 0, 0, 0, 0, 0, 0)
SECTIONS = [
    ("Fixed gain (§5.1, figures 5.2-5.3)",
     "The fixed gain (linearised at psi* = 0) tracks the circle flown at constant yaw; with the yaw "
     "tangent to the path it loses stability after about 30 % of the lap, once the yaw deviation "
     "reaches about 2 pi / 3.",
     [Case("fixed-circle", "circle", "fixed", plot="fixed-circle"),
      Case("fixed-tangent", "circle-tangent", "fixed", plot="fixed-tangent")]),
    ("Switching tolerance on the tangent-yaw circle (§5.2, figure 5.5)",
     "Tracking improves markedly from psi_tol = pi/2 to pi/3, and little more to pi/6.",
     [Case("switch-pi2", "circle-tangent", "switch", psi_tol=PI / 2, force=True),
      Case("switch-pi3", "circle-tangent", "switch", psi_tol=PI / 3, force=True),
      Case("switch-pi6", "circle-tangent", "switch", psi_tol=PI / 6, plot="switch-pi6"),
      Case("sector-pi2", "circle-tangent", "sector", psi_tol=PI / 2, force=True),
      Case("sector-pi6", "circle-tangent", "sector", psi_tol=PI / 6)]),
    ("Helix: P and PI, state and output feedback (§5.2-5.5, figures 5.6, 5.7, 5.11, 5.14, 5.15, 5.19, 5.20)",
     "P tracks with a steady-state error in z and psi; PI (w_sigma = 0.1) removes it, with some "
     "overshoot in x and y; output feedback differs only at the start while the observer converges.",
     [Case("helix-p-state", "helix", plot="helix-p-state"),
      Case("helix-pi-state", "helix", control="pi", w_sigma=0.1),
      Case("helix-p-output", "helix", feedback="output", x_hat_error=ERR),
      Case("helix-pi-output", "helix", control="pi", w_sigma=0.1, feedback="output", x_hat_error=ERR,
           plot="helix-pi-output")]),
    ("Lissajous: P and PI, state and output feedback (§5.2-5.5, figures 5.8, 5.9, 5.12, 5.16, 5.17, 5.21, 5.22)",
     "Switching is frequent where the yaw turns fast (the corners); the z steps of 4 m and 8 m are "
     "followed; PI (w_sigma = 1) overshoots the steps but settles without error. The literal curve "
     "(a = 2, b = 3 rad/s) is not flyable: we fly it time-scaled by c = 0.2.",
     [Case("liss-p-state", "lissajous", plot="liss-p-state"),
      Case("liss-pi-state", "lissajous", control="pi"),
      Case("liss-p-output", "lissajous", feedback="output", x_hat_error=ERR),
      Case("liss-pi-output", "lissajous", control="pi", feedback="output", x_hat_error=ERR,
           plot="liss-pi-output"),
      Case("liss-literal", "lissajous", over=(("time_scale", 1.0),))]),
    ("Control effort: R = 0.001 I versus R = I (§5.6, figures 5.23-5.25)",
     "R = 0.001 I gives very large control signals, especially at the z steps; R = I reduces them "
     "considerably at the cost of tracking.",
     [Case("liss-r0001", "lissajous", psi_tol=PI / 6),
      Case("liss-r1", "lissajous", wu=1.0, force=True, plot="liss-r1")]),
    ("Switching frequency and the jumps in u (§5.6, figures 5.26-5.27)",
     "Smaller psi_tol (pi/6, pi/18, pi/180) makes the jumps in u3 at each switch smaller.",
     [Case("jump-pi6", "lissajous", "switch", psi_tol=PI / 6),
      Case("jump-pi18", "lissajous", "switch", psi_tol=PI / 18),
      Case("jump-pi180", "lissajous", "switch", psi_tol=PI / 180)]),
    ("Beyond the thesis: continuous schedulers (§6.2)",
     "The thesis proposes interpolating the point designs to remove the discontinuities.",
     [Case("cont-switch", "lissajous", "switch"),
      Case("cont-sector", "lissajous", "sector"),
      Case("cont-interp", "lissajous", "interp"),
      Case("cont-exact", "lissajous", "exact", plot="cont-exact")]),
    ("Beyond the thesis: reference feedforward",
     "The thesis regulates to x_ss = C^T r (zero velocity), so a moving reference lags. With the "
     "flatness feedforward (x_ref, u_ref) the lag disappears.",
     [Case(f"ff-{s}-{ff}", s, control="pi", feedforward=ff == "on")
      for s in ("circle", "circle-tangent", "helix", "lissajous") for ff in ("off", "on")]),
]

COLS = ("scheduler", "control", "feedback", "psi_tol", "wu", "ff", "rmse_pos_m", "max_pos_err_m",
        "lag_m", "rmse_z_m", "rmse_yaw_rad", "final_yaw_err_rad", "switches", "u_peak", "u_jump_max",
        "observer_err_at_3s", "diverged")


def register(sub) -> None:
    p = sub.add_parser("report", help="regenerate the chapter-5 results page (markdown + PNGs)",
                       description=__doc__)
    p.add_argument("--out", default="docs/results", help="output folder (default docs/results)")
    p.add_argument("--only", action="append", help="run only the cases with this key (repeatable)")
    p.set_defaults(func=run)


def _table(tables: dict, case: Case):
    from gs_core.config import Config
    from gs_core.design import build_table

    width = PI / 180 if case.scheduler == "switch" else case.psi_tol
    key = (case.control, case.wu, case.w_sigma, round(width, 9))
    if key not in tables:
        # the thesis' model as printed: no tilt limit (its divergences are part of chapter 5)
        cfg = Config().replace(design={"control": case.control, "wu": (case.wu,) * 4,
                                       "w_sigma": case.w_sigma, "psi_tol": case.psi_tol},
                               limits={"max_tilt": math.inf})
        tables[key] = build_table(cfg, width)[0]
    return tables[key]


def run_case(case: Case, tables: dict):
    import numpy as np

    from gs_core.controller import Controller
    from gs_core.reference import make_scenario
    from sim.closed_loop import simulate
    from sim.metrics import metrics

    table = _table(tables, case)
    ctl = Controller(table, feedback=case.feedback, scheduler=case.scheduler,
                     psi_tol=case.psi_tol if case.scheduler == "switch" else None, force=case.force)
    traj = make_scenario(case.scenario, **dict(case.over))
    err = None if case.x_hat_error is None else np.array(case.x_hat_error)
    res = simulate(ctl, traj, feedforward=case.feedforward, x_hat0_error=err)
    return res, metrics(res, scenario=case.scenario)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    return str(v)


def _row(case: Case, m: dict) -> list[str]:
    tol = {PI / 2: "pi/2", PI / 3: "pi/3", PI / 6: "pi/6", PI / 18: "pi/18", PI / 180: "pi/180"}
    vals = {"scheduler": case.scheduler, "control": case.control.upper(), "feedback": case.feedback,
            "psi_tol": "-" if case.scheduler in ("fixed", "exact") else tol.get(case.psi_tol, f"{case.psi_tol:.3g}"),
            "wu": f"{case.wu:g}", "ff": "yes" if case.feedforward else "no"}
    out = [case.key, case.scenario + ("" if not case.over else " " + ",".join(f"{k}={v}" for k, v in case.over))]
    for c in COLS:
        out.append(vals[c] if c in vals else _fmt(m.get(c)))
    if m.get("diverged"):
        out[-1] = f"yes, t = {m['t_end_s']:.2f} s: {m.get('diverged_reason') or ''}"
    return out


def run(args) -> int:
    from tools.plots import plot_result

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = [c for _, _, cs in SECTIONS for c in cs]
    if args.only:
        cases = [c for c in cases if c.key in set(args.only)]
        if not cases:
            raise ValueError(f"no case with key(s) {args.only}")
    try:
        from tqdm import tqdm
        bar = tqdm(total=len(cases), desc="gsq report", disable=not sys.stderr.isatty())
    except ImportError:  # pragma: no cover - tqdm is in the cli extra
        bar = None
    tables: dict = {}
    results: dict = {}
    t0 = time.perf_counter()
    for c in cases:
        res, m = run_case(c, tables)
        results[c.key] = (c, res, m)
        if c.plot:
            plot_result(res, out / f"{c.plot}.png", metrics=m)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(c.key)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    lines = ["# Results: the thesis' chapter 5, reproduced", "",
             "Generated by `gsq report --out docs/results` (do not edit by hand). Offline simulation: "
             "plant RK4 at 1 kHz, core at 100 Hz (discrete-time design, docs/design.md), Appendix A "
             "parameters, Q weights 10, R = 0.001 I, observer by pole placement (0.4 x the controller's "
             "poles), saturation 0 <= u1 <= 2 g, |u2|, |u3| <= 20, |u4| <= 10 rad/s^2. Output-feedback rows "
             "start with a (0.5, 0.5, 0.5) m / 0.2 rad initial estimate error. Errors are true state "
             "minus reference; `lag_m` is the mean position error over the second half of the run; "
             "`u_jump_max` is the largest change of each input between consecutive steps.", ""]
    head = ["case", "scenario", *COLS]
    for title, thesis, cs in SECTIONS:
        present = [c for c in cs if c.key in results]
        if not present:
            continue
        lines += [f"## {title}", "", f"**Thesis:** {thesis}", ""]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for c in present:
            lines.append("| " + " | ".join(_row(c, results[c.key][2])) + " |")
        lines.append("")
        for c in present:
            if c.key == "fixed-tangent":
                _, res, m = results[c.key]
                dev = abs(float(res.x[-1, 5]))
                dcrit = _table(tables, c).delta_crit["state"]
                lines += [f"**Ours:** the fixed gain on the tangent-yaw circle "
                          f"{'diverges' if m['diverged'] else 'survives'} at t = {res.t_end:.2f} s, "
                          f"{100 * res.t_end / 20.0:.0f} % of the lap, at a yaw deviation of {dev:.2f} rad "
                          f"({dev / (2 * PI / 3):.2f} x 2 pi / 3). The frozen closed loop of the same "
                          f"design is unstable beyond delta_crit = {dcrit:.2f} rad: the error grows "
                          f"from there and becomes visible later, as the thesis saw.", ""]
        for c in present:
            if c.plot:
                lines += [f"![{c.key}]({c.plot}.png)", ""]
    lines += [f"_{len(results)} runs in {wall:.1f} s of wall time._", ""]
    (out / "README.md").write_text("\n".join(lines))
    print(f"gsq report: {len(results)} runs in {wall:.1f} s; wrote {out / 'README.md'} and "
          f"{sum(1 for c in cases if c.plot)} figures")
    return 0
