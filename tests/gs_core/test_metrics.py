"""gs_core.metrics: the norm of the position errors (the same bits as np.linalg.norm) and the
JSON conversion."""
from __future__ import annotations

import math

import numpy as np

from gs_core.metrics import _norm3, json_safe, tracking_metrics


def test_the_error_norm_is_numpys_bit_for_bit():
    e = np.random.default_rng(2).normal(0.0, 3.0, (7, 1001, 3))
    e[0, :5] = [[0.0, 0.0, 0.0], [1e-200, 0.0, 0.0], [1e150, 1e150, 0.0], [-0.0, 3.0, 4.0],
                [np.inf, 0.0, 1.0]]
    assert np.array_equal(_norm3(e), np.linalg.norm(e, axis=-1))
    assert np.array_equal(_norm3(e[3]), np.linalg.norm(e[3], axis=-1))


def test_tracking_metrics_of_a_known_error():
    n = 100
    pos = np.zeros((n, 3))
    pos[:, 0] = 3.0
    pos[:, 1] = 4.0
    r = np.zeros((n, 4))
    m = tracking_metrics(pos, np.zeros(n), r, np.zeros((n, 4)))
    assert m["rmse_pos_m"] == 5.0 and m["max_pos_err_m"] == 5.0 and m["lag_m"] == 5.0
    assert m["rmse_x_m"] == 3.0 and m["rmse_yaw_rad"] == 0.0


def test_json_safe():
    v = json_safe({"a": [1.0, math.nan, np.float64(math.inf), np.float64(2.5)],
                   "b": (np.int64(3), np.bool_(True)), "c": np.array([1.0, -math.inf]),
                   "d": {"e": -math.inf, "f": True, "g": None, "h": "x"}, "i": 7})
    assert v == {"a": [1.0, None, None, 2.5], "b": [3, True], "c": [1.0, None],
                 "d": {"e": None, "f": True, "g": None, "h": "x"}, "i": 7}
    assert type(v["a"][3]) is float and type(v["b"][0]) is int and type(v["b"][1]) is bool
