"""The vehicle profile format (gs_core.vehicle_profile): round trip and refusals."""
import pytest

from gs_core.vehicle_profile import IDEAL, AxisResponse, VehicleProfile


def test_round_trip_through_toml(tmp_path):
    tomli_w = pytest.importorskip("tomli_w")
    p = tmp_path / "v.toml"
    p.write_bytes(tomli_w.dumps({"profile": IDEAL.to_dict()}).encode())
    back = VehicleProfile.from_toml(p)
    assert back == IDEAL
    assert back.axes == (IDEAL.pitch, IDEAL.roll, IDEAL.yaw)


@pytest.mark.parametrize("change, words", [
    ({"hover_thrust": 1.2}, "hover_thrust"),
    ({"drag": -1.0}, "drag"),
    ({"roll": {"wn": 0.0}}, "wn"),
    ({"pitch": {"wn": 5.0, "delay": float("nan")}}, "delay"),
    ({"yaw": {"wn": 5.0, "tau": 1.0}}, "unknown"),
    ({"colour": "red"}, "unknown key"),
])
def test_bad_profiles_are_refused_with_the_key(change, words):
    d = IDEAL.to_dict()
    d.update(change)
    with pytest.raises(ValueError, match=words):
        VehicleProfile.from_dict(d)


def test_missing_axis_and_file_errors(tmp_path):
    d = IDEAL.to_dict()
    del d["yaw"]
    with pytest.raises(ValueError, match="lacks"):
        VehicleProfile.from_dict(d)
    with pytest.raises(ValueError, match="not found"):
        VehicleProfile.from_toml(tmp_path / "none.toml")
    (tmp_path / "empty.toml").write_text("[other]\n")
    with pytest.raises(ValueError, match="no \\[profile\\]"):
        VehicleProfile.from_toml(tmp_path / "empty.toml")
    assert AxisResponse(3.0).zeta == 1.0
    assert IDEAL.max_delay == 0.0


def test_drag_quadratic_is_optional_validated_and_written_only_when_set(tmp_path):
    tomli_w = pytest.importorskip("tomli_w")
    d = IDEAL.to_dict()
    assert "drag_quadratic" not in d  # a linear-drag profile serialises as before
    assert VehicleProfile.from_dict(d).drag_quadratic == 0.0
    for bad in (-0.01, float("nan"), float("inf"), "0.03", True):
        with pytest.raises(ValueError, match="drag_quadratic"):
            VehicleProfile.from_dict(dict(d, drag_quadratic=bad))
    q = VehicleProfile.from_dict(dict(d, drag_quadratic=0.033))
    assert q.drag_quadratic == 0.033 and q.to_dict()["drag_quadratic"] == 0.033
    p = tmp_path / "q.toml"
    p.write_bytes(tomli_w.dumps({"profile": q.to_dict()}).encode())
    assert VehicleProfile.from_toml(p) == q
    # an explicit 0 loads as the profile without the key
    assert VehicleProfile.from_dict(dict(d, drag_quadratic=0)) == IDEAL
