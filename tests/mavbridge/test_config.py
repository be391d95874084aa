"""mavbridge.config: the [bridge] table, read by gs_core.config's one TOML loader and table check."""
from __future__ import annotations

import pytest

from mavbridge.config import BridgeConfig


def test_bridge_table_is_read_and_other_tables_left_to_their_owners(tmp_path):
    f = tmp_path / "cfg.toml"
    f.write_text('[design]\nwx = 5.0\n[bridge]\nrate_hz = 50.0\nprofile = "ardupilot"\n')
    cfg = BridgeConfig.from_toml(f)
    assert cfg.rate_hz == 50.0 and cfg.profile == "ardupilot" and cfg.dt == 0.02
    assert cfg.hover_thrust == 0.5  # untouched default


@pytest.mark.parametrize("text, match", [
    ("[bridge]\nrate_hzz = 1\n", r"bridge.toml: unknown key\(s\) \['rate_hzz'\] in \[bridge\]"),
    ('[bridge]\nrate_hz = "fast"\n', "bridge.toml: bridge.rate_hz must be a finite number > 0"),
    ("bridge = 1\n", r"bridge.toml: \[bridge\] must be a table"),
    ("[bridge\n", "not valid TOML"),
])
def test_bad_bridge_tables_name_the_file_table_and_key(tmp_path, text, match):
    f = tmp_path / "bridge.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        BridgeConfig.from_toml(f)
