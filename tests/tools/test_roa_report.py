"""The report of ``gsq design --roa`` (tools/roa_report.py): the plot draws every certified
set it has, state and output feedback, frozen and switched."""
import numpy as np
import pytest

from gs_core import roa
from tools import roa_report

# one worker computes the shared switched output-feedback SDP for these and tests/tools/test_roa.py's
# (make test: xdist --dist loadgroup; conftest's switched_output_pi4)
pytestmark = pytest.mark.xdist_group("switched_output_pi4")

@pytest.fixture(scope="module")
def table(table_pi4):
    return table_pi4


@pytest.fixture(scope="module")
def report(table, switched_output_pi4):
    # 3 yaw samples for the switched output-feedback SDP (verified on 7); the CLI uses 7
    return roa_report.build_report(table, n_grid_output=3, switched_output=switched_output_pi4)


def _on_boundary(pts, X, c, ia, ib):
    """d' X d / c of every point of a slice curve (1 on the ellipse's boundary)."""
    S = X[np.ix_([ia, ib], [ia, ib])]
    return np.einsum("in,ij,jn->n", pts, S, pts) / c


def _axis_crossing(pts):
    """The curve's positive crossing of its first axis (second coordinate 0)."""
    a, b = pts
    j = next(j for j in range(pts.shape[1] - 1) if a[j] > 0 and b[j] * b[j + 1] <= 0
             and b[j] != b[j + 1])
    return a[j] - b[j] * (a[j + 1] - a[j]) / (b[j + 1] - b[j])


def test_slice_ellipse_by_hand():
    X = np.eye(12)
    X[0, 0] = 4.0
    pts = roa_report.slice_ellipse(X, 1.0, 0, 6, n=5)
    assert pts.shape == (2, 5)
    assert np.allclose(np.abs(pts).max(axis=1), [0.5, 1.0])
    assert np.allclose(_on_boundary(pts, X, 1.0, 0, 6), 1.0)
    with pytest.raises(ValueError, match=r"\(12, 12\)"):
        roa_report.slice_ellipse(np.eye(3), 1.0, 0, 1)
    with pytest.raises(ValueError, match="c must be"):
        roa_report.slice_ellipse(X, 0.0, 0, 1)
    with pytest.raises(ValueError, match="distinct"):
        roa_report.slice_ellipse(X, 1.0, 2, 2)


def test_zoom_limits_fit_each_axis_on_its_own():
    """The zoomed row scales each axis to the curves' own extent along it: a set 100x longer
    along its second axis than its first is not drawn flat against the first."""
    X = np.eye(12)
    X[0, 0] = 1e4  # extent 0.01 along the first axis, 1 along the second
    thin = roa_report.slice_ellipse(X, 1.0, 0, 6)
    round_ = roa_report.slice_ellipse(np.eye(12) * 16.0, 1.0, 0, 6)  # 0.25 along both
    xm, ym = roa_report.zoom_limits([thin])
    assert (xm, ym) == pytest.approx((0.0125, 1.25), rel=1e-6)
    xm, ym = roa_report.zoom_limits([thin, round_], margin=1.0)
    assert (xm, ym) == pytest.approx((0.25, 1.0), rel=1e-6)
    assert roa_report.zoom_limits([]) == (1.0, 1.0)


@pytest.mark.slow  # the report's switched output-feedback SDP: about 30 s
def test_plot_draws_the_output_feedback_certificates(table, report, tmp_path):
    """Every slice has the four certified curves, labelled apart; the output-feedback ones are
    the level sets of V of the plant's initial error with the estimate from the first
    measurement (frozen: checked against output_roa computed here; switched: its axis
    crossings are the report's bounds along the axis), not the state-feedback ones."""
    rep = report
    assert rep["output_switched"]["c"] > 0, rep["output_switched"]["note"]
    drawn = roa_report.plot_report(rep, str(tmp_path / "roa.png"))
    labels = [label for _, label, _ in roa_report.CERTIFIED]
    assert len(set(labels)) == 4
    out = roa.output_roa(table, 0)
    fro = roa.frozen_roa(table, 0)
    idx = {n: i for i, n in enumerate(roa.STATE_NAMES)}
    assert set(drawn) == {f"{a}/{b}" for a, b in roa_report.SLICES}
    for a, b in roa_report.SLICES:
        got = drawn[f"{a}/{b}"]
        assert list(got) == labels  # no sampled boundary without --roa-sample
        ia, ib = idx[a], idx[b]
        o = got["certified, output feedback, frozen"]
        s = got["certified, output feedback, switched"]
        assert np.allclose(_on_boundary(o, out.x_block, out.c, ia, ib), 1.0)
        assert np.allclose(_on_boundary(got["certified, state feedback, frozen"], fro.x_block,
                                        fro.c, ia, ib), 1.0)
        assert not np.allclose(_on_boundary(o, fro.x_block, fro.c, ia, ib), 1.0, rtol=1e-2)
        for key, pts in (("output", o), ("output_switched", s)):
            along = rep[key]["bounds"][a]["along"]
            assert _axis_crossing(pts) == pytest.approx(along, rel=1e-3), (a, b, key)
            assert _axis_crossing(pts[::-1]) == pytest.approx(rep[key]["bounds"][b]["along"],
                                                              rel=1e-3), (a, b, key)
    # a report without a switched output certificate (none found) draws the other three
    rep2 = {**rep, "output_switched": {**rep["output_switched"], "c": 0.0}}
    curves = roa_report.certified_curves(rep2)
    assert all([k for k, *_ in v] == ["frozen", "switched", "output"] for v in curves.values())
