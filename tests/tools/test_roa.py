"""The sampled region of attraction (tools/roa_sample.py), its containment of the certified
one (gs_core/roa.py) on a small case, and ``gsq design --roa``."""
import json
import math

import numpy as np
import pytest

from gs_core import roa
from tools import roa_sample


@pytest.fixture(scope="module")
def table(table_pi4):
    return table_pi4


def test_converged_definition(table):
    psi = float(table.psi_star[0])
    assert roa_sample.run_from(table, roa_sample.direction(x=0.5), psi_ref=psi, duration=10.0)
    # 90 deg of pitch is a divergence at once; a 30 m offset cannot settle in 2 s
    assert roa_sample.run_from(table, roa_sample.direction(theta=1.6), psi_ref=psi,
                               duration=2.0, why=True) == (False, "diverged")
    assert roa_sample.run_from(table, roa_sample.direction(x=30.0), psi_ref=psi,
                               duration=2.0, why=True) == (False, "not settled")
    with pytest.raises(ValueError, match="12 finite"):
        roa_sample.run_from(table, np.zeros(3))
    with pytest.raises(ValueError, match="unknown state"):
        roa_sample.direction(w=1)


def test_bisection_is_bounded_and_brackets(table):
    psi = float(table.psi_star[0])
    r = roa_sample.bisect_direction(table, "theta", roa_sample.direction(theta=1.0), s0=0.5,
                                    max_doublings=3, n_bisect=3, psi_ref=psi, duration=3.0)
    assert r.runs <= 3 + 1 + 3
    assert r.s_fail is not None and r.s < r.s_fail and r.s_fail - r.s <= 0.5 / 2 ** 3 + 1e-12
    assert r.s < math.pi / 2 <= r.s_fail + 1e-12 or r.fail_reason == "not settled"
    # a yaw error is searched no further than pi
    y = roa_sample.bisect_direction(table, "psi", roa_sample.direction(psi=1.0), s0=2.0,
                                    max_doublings=3, n_bisect=0, psi_ref=psi, duration=6.0)
    assert y.s <= math.pi and y.runs <= 4


def test_certified_lies_inside_sampled(table):
    """Every certified bound (frozen, and switched at the table's width) is <= the sampled
    one along it, and points drawn inside the certified ellipsoid all converge."""
    psi = float(table.psi_star[0])
    fro = roa.frozen_roa(table, 0)
    sw = roa.switched_roa(table, 0)
    sets = [fro, sw]
    assert fro.c > 0 and sw.c > 0
    for name in ("x", "vz", "theta", "psi", "x+vx"):
        d = roa_sample.DIRECTIONS[name]
        cert = max(s.along(d) for s in sets)
        # the sampled bound starts at the certified one: it is >= it iff that run converges
        r = roa_sample.bisect_direction(table, name, d, s0=cert, max_doublings=0, n_bisect=0,
                                        psi_ref=psi, duration=8.0)
        assert r.s >= cert > 0, (name, r)
    rng = np.random.default_rng(0)
    for s in sets:
        Lc = np.linalg.cholesky(np.linalg.inv(s.x_block))
        for _ in range(3):
            v = rng.normal(size=12)
            x = Lc @ (v / np.linalg.norm(v)) * math.sqrt(s.c) * rng.uniform(0.5, 1.0)
            assert roa_sample.run_from(table, x, psi_ref=psi, duration=8.0), (s.kind, x)


@pytest.mark.xdist_group("switched_output_pi4")   # the SDP once per run (test_roa_report.py)
def test_certified_output_feedback_lies_inside_sampled_output_feedback(table, switched_output_pi4):
    """The output-feedback certificates (gs_core.roa.output_roa, frozen, and switched_roa
    with feedback="output", here on 3 yaw samples verified on 7) against the nonlinear
    closed loop with the observer (run_from(feedback="output"): the estimate starts from the
    first measurement, as the certificates' init map assumes): every certified bound along
    a direction converges, and so do points drawn inside each certified set."""
    psi = float(table.psi_star[0])
    out = roa.output_roa(table, 0)
    sw = switched_output_pi4
    assert out.c > 0 and sw.c > 0, sw.note
    for name in ("x", "vz", "theta", "psi", "x+vx"):
        d = roa_sample.DIRECTIONS[name]
        cert = max(out.along(d), sw.along(d))
        r = roa_sample.bisect_direction(table, name, d, s0=cert, max_doublings=0, n_bisect=0,
                                        psi_ref=psi, duration=8.0, feedback="output")
        assert r.s >= cert > 0, (name, r)
    rng = np.random.default_rng(1)
    for s in (out, sw):
        Lc = np.linalg.cholesky(np.linalg.inv(s.x_block))
        for _ in range(3):
            v = rng.normal(size=12)
            x = Lc @ (v / np.linalg.norm(v)) * math.sqrt(s.c) * rng.uniform(0.5, 1.0)
            assert roa_sample.run_from(table, x, psi_ref=psi, duration=8.0,
                                       feedback="output"), (s.kind, x)


def test_gsq_design_roa(tmp_path, capsys):
    from tools.cli import main
    from gs_core.table import GainTable

    out, js, png = tmp_path / "t.npz", tmp_path / "roa.json", tmp_path / "roa.png"
    rc = main(["design", "--psi-tol", "0.7854", "--out", str(out), "--quiet", "--roa",
               "--roa-json", str(js), "--roa-plot", str(png)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "region of attraction" in text and "frozen   sector 1: c = " in text
    assert "output feedback (observer, estimate from the first measurement; frozen, sector 1): c = " in text
    assert "output feedback, switched (yaw free in psi*_k +- 0.423 rad, the neighbours' K and L): c = " in text
    data = json.loads(js.read_text())
    assert len(data["frozen"]) == 8 and data["switched"][0]["c"] > 0 and data["frozen"][0]["c"] > 0
    assert data["output"]["kind"] == "output" and data["output"]["c"] > 0
    o = data["output_switched"]
    assert o["kind"] == "switched_output" and o["c"] > 0 and "verified" in o["note"]
    assert png.stat().st_size > 10_000
    t = GainTable.load(out)
    assert t.meta["roa"]["frozen"]["c"] == pytest.approx(data["frozen"][0]["c"])
    assert t.meta["roa"]["output_switched"]["c"] == pytest.approx(o["c"])
    assert main(["design", "--out", str(out), "--roa-json", str(js)]) == 2
    assert "need --roa" in capsys.readouterr().err
