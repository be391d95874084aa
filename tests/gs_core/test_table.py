import json
import zipfile

import numpy as np
import pytest

from gs_core.table import GainTable


def test_save_load_round_trip_is_exact(table_pi, tmp_path):
    path = tmp_path / "t.npz"
    digest = table_pi.save(path)
    t = GainTable.load(path)
    assert t.content_hash == digest == table_pi.content_hash
    for name in ("psi_star", "K", "L", "K_fixed", "L_fixed"):
        assert np.array_equal(getattr(t, name), getattr(table_pi, name))
    assert t.meta == table_pi.meta
    assert t.config == table_pi.config


def test_saving_twice_gives_identical_bytes(table_p, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    table_p.save(a)
    table_p.save(b)
    assert GainTable.load(a).content_hash == GainTable.load(b).content_hash


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d.update(changes)
    with open(dst, "wb") as fh:
        np.savez(fh, **d)


def test_modified_gain_is_refused_by_the_hash(table_pi, tmp_path):
    src, dst = tmp_path / "t.npz", tmp_path / "bad.npz"
    table_pi.save(src)
    K = np.array(table_pi.K)
    K[3, 0, 0] += 1e-9
    _rewrite(src, dst, K=K)
    with pytest.raises(ValueError, match="hash mismatch"):
        GainTable.load(dst)


def test_modified_metadata_is_refused_by_the_hash(table_pi, tmp_path):
    src, dst = tmp_path / "t.npz", tmp_path / "bad.npz"
    table_pi.save(src)
    meta = dict(table_pi.meta)
    meta["design"] = {**meta["design"], "dt": 0.02}
    _rewrite(src, dst, meta=np.array(json.dumps(meta)))
    with pytest.raises(ValueError, match="hash mismatch"):
        GainTable.load(dst)


def test_wrong_shapes_are_refused(table_pi, tmp_path):
    src, dst = tmp_path / "t.npz", tmp_path / "bad.npz"
    table_pi.save(src)
    _rewrite(src, dst, L=np.zeros((12, 12, 3)))
    with pytest.raises(ValueError, match="L must have shape"):
        GainTable.load(dst)
    _rewrite(src, dst, K=np.zeros((12, 4, 13)))
    with pytest.raises(ValueError, match="K must have shape"):
        GainTable.load(dst)


def test_not_a_table(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="not a readable gain table"):
        GainTable.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ValueError, match="missing"):
        GainTable.load(other)
    with pytest.raises(ValueError, match="not found"):
        GainTable.load(tmp_path / "nope.npz")


def test_truncated_file_is_refused(table_pi, tmp_path):
    src = tmp_path / "t.npz"
    table_pi.save(src)
    data = src.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError):
        GainTable.load(cut)


def test_file_needs_no_pickle(table_pi, tmp_path):
    src = tmp_path / "t.npz"
    table_pi.save(src)
    with zipfile.ZipFile(src) as z:
        names = set(z.namelist())
    assert {"K.npy", "L.npy", "meta.npy", "hash.npy"} <= names
    with np.load(src, allow_pickle=False) as z:  # would raise if any entry needed pickle
        for k in z.files:
            z[k]


def test_sector_of_follows_6_1(table_pi):
    w = table_pi.sector_width
    assert table_pi.sector_of(0.0) == 0
    assert table_pi.sector_of(w - 1e-12) == 0
    assert table_pi.sector_of(w) == 1
    assert table_pi.sector_of(-1e-9) == 11
    assert table_pi.sector_of(12 * np.pi + 0.1) == 0


def _rewrite_meta(table, dst, edit):
    """Save ``table`` with its metadata changed by ``edit(meta)`` and a matching content hash
    (a consistent file whose metadata is bad, not a corrupted one)."""
    from gs_core.table import content_hash

    meta = json.loads(json.dumps(table.meta))
    edit(meta)
    arrays = {n: getattr(table, n) for n in ("psi_star", "K", "L", "K_fixed", "L_fixed")}
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays, meta=np.array(json.dumps(meta)),
                 hash=np.array(content_hash(arrays, meta)), format_version=np.array(1))


def _set(path, value):
    def edit(meta):
        d = meta
        for k in path[:-1]:
            d = d[k]
        if value is KeyError:
            del d[path[-1]]
        else:
            d[path[-1]] = value
    return edit


@pytest.mark.parametrize("path, value, match", [
    (("design", "dt"), 0, "dt must be > 0"),
    (("design", "dt"), -0.01, "dt must be > 0"),
    (("design", "dt"), "fast", "dt"),
    (("design", "dt"), None, "dt"),
    (("design", "psi_tol"), 0, "psi_tol"),
    (("params", "m"), -1.0, "m"),
    (("limits", "u1_max"), 0.0, "u1_max"),
    (("limits", "u_ang_max"), [1.0], "u_ang_max"),
    (("delta_crit", "state"), -1.0, "delta_crit.state"),
    (("delta_crit", "output"), KeyError, "delta_crit"),
    (("psi_fixed",), "north", "psi_fixed"),
    (("design",), [1, 2], "design"),
])
def test_bad_metadata_is_one_clear_error_on_load(table_pi, tmp_path, path, value, match):
    src = tmp_path / "good.npz"
    table_pi.save(src)
    assert GainTable.load(src).dt == table_pi.dt  # the helper itself writes loadable files
    dst = tmp_path / "bad.npz"
    _rewrite_meta(table_pi, dst, _set(path, value))
    with pytest.raises(ValueError, match="bad metadata") as e:
        GainTable.load(dst)
    assert match in str(e.value) and "\n" not in str(e.value)
