"""tools.step_bound: the least squared error of any acceleration-bounded height step."""
from __future__ import annotations

import math

import pytest

from tools.step_bound import main, min_step_cost


def test_below_the_centred_bang_bang_and_scaling_as_dz_to_the_five_halves():
    a, dz = 4.9, 4.0
    j = min_step_cost(dz, a, a)
    # the centred bang-bang (+a to the step, -a after it) is one feasible trajectory:
    # 2 * integral of (a t^2 / 2)^2 over [0, sqrt(dz / a)] = a^2 (dz / a)^(5/2) / 10
    bang = a * a * (dz / a) ** 2.5 / 10.0
    assert 0.85 * bang < j < bang
    # dimensional analysis: J = dz^2 T with T ~ sqrt(dz / a), so J ~ dz^(5/2) at a fixed a
    assert min_step_cost(1.0, a, a) * 4.0 ** 2.5 == pytest.approx(j, rel=0.02)
    # more authority, less error; a step down with the bounds swapped costs the same
    assert min_step_cost(dz, 9.81, 6.87) < j
    assert min_step_cost(-dz, 6.87, 9.81) == pytest.approx(min_step_cost(dz, 9.81, 6.87), rel=1e-3)


def test_bad_input_is_a_clear_error(capsys):
    for bad in ((0.0, 1.0, 1.0), (1.0, -1.0, 1.0), (math.nan, 1.0, 1.0)):
        with pytest.raises(ValueError, match="need dz != 0"):
            min_step_cost(*bad)
    assert main(["--dz", "4", "--accel-up", "0", "--accel-down", "1", "--duration", "30"]) == 2
    assert "need dz != 0" in capsys.readouterr().err
    assert main(["--dz", "4", "--accel-up", "9.81", "--accel-down", "6.87", "--steps", "2",
                 "--duration", "30", "--xy", "0.13"]) == 0
    out = capsys.readouterr().out
    assert "z RMSE floor over 30 s with 2 step(s)" in out and "with xy 0.13 m" in out
