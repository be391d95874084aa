"""tools.design_cache: the designed tables gsq fly / simulate / hil keep between runs."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gs_core.config import Config
from gs_core.design import build_table
from gs_core.vehicle_profile import resolve_profile
from tools import design_cache
from tools.cli import main


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "tables"
    monkeypatch.setenv("GSQ_CACHE_DIR", str(d))
    return d


def _same(a, b):
    for n in ("psi_star", "K", "L", "K_fixed", "L_fixed"):
        assert np.array_equal(getattr(a, n), getattr(b, n)), n
    assert a.meta == b.meta
    assert a.content_hash == b.content_hash


def test_the_key_follows_every_design_input():
    cfg = Config()
    k = design_cache.design_key
    base = k(cfg, math.pi / 6)
    assert base == k(Config(), math.pi / 6)                      # equal inputs, equal key
    others = {k(cfg, math.pi / 4),                               # sector width
              k(cfg.replace(design={"wu": (1.0,) * 4}), math.pi / 6),
              k(cfg.replace(observer={"factor": 3.0}), math.pi / 6),
              k(cfg.replace(params={"m": 2.1}), math.pi / 6),
              k(cfg.replace(limits={"u1_max": 25.0}), math.pi / 6),
              k(cfg, math.pi / 6, resolve_profile("gsq-vehicle-px4")),
              k(cfg, math.pi / 6, resolve_profile("arducopter-sitl"))}
    assert base not in others and len(others) == 7


def test_a_miss_designs_and_stores_then_a_hit_loads_the_same_table(cache):
    prof = resolve_profile("gsq-vehicle-px4")
    t1, hit1 = design_cache.cached_table(Config(), math.pi / 6, prof)
    assert not hit1 and len(list(cache.glob("*.npz"))) == 1
    assert not list(cache.glob(".*.tmp"))                        # written under a temporary name
    t2, hit2 = design_cache.cached_table(Config(), math.pi / 6, prof)
    assert hit2
    _same(t1, t2)
    _same(t2, build_table(Config(), math.pi / 6, profile=prof)[0])


def test_a_corrupt_entry_is_designed_again_and_replaced(cache):
    t1, _ = design_cache.cached_table(Config(), math.pi / 4)
    (entry,) = cache.glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:200])                  # truncated
    t2, hit = design_cache.cached_table(Config(), math.pi / 4)
    assert not hit
    _same(t1, t2)
    assert design_cache.cached_table(Config(), math.pi / 4)[1]   # the replaced entry reads


def test_switched_off_or_unwritable_it_still_designs(tmp_path, monkeypatch):
    monkeypatch.setenv("GSQ_CACHE_DIR", "")
    assert design_cache.cache_dir() is None
    t, hit = design_cache.cached_table(Config(), math.pi / 4)
    assert not hit and t.n_sectors == 8
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("GSQ_CACHE_DIR", str(blocker / "tables"))
    t, hit = design_cache.cached_table(Config(), math.pi / 4)
    assert not hit and t.n_sectors == 8
    t, hit = design_cache.cached_table(Config(), math.pi / 4, use_cache=False)
    assert not hit


def test_default_place_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("GSQ_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert design_cache.cache_dir() == tmp_path / "gsq" / "tables"


def test_gsq_simulate_gives_the_same_run_from_the_cache(cache, tmp_path):
    args = ["simulate", "--scenario", "hover", "--set", "duration=2", "--psi-tol", "0.7854"]
    runs = []
    for k in range(2):
        out = tmp_path / f"r{k}.json"
        assert main([*args, "--json", str(out)]) == 0
        runs.append(json.loads(out.read_text()))
    assert len(list(cache.glob("*.npz"))) == 1
    for key in ("rmse_pos_m", "u_peak", "observer_err_at_3s", "switches"):
        assert runs[0][key] == runs[1][key], key
    # --no-design-cache neither reads nor writes it
    for f in cache.glob("*.npz"):
        f.unlink()
    assert main([*args, "--no-design-cache", "--json", str(tmp_path / "r2.json")]) == 0
    assert not list(cache.glob("*.npz"))
