"""tools.autopilots without starting anything: where the stacks are, PX4's command links."""
from __future__ import annotations

import os

import pytest

from tools import autopilots


def test_the_folder_is_beside_the_repository_unless_overridden(monkeypatch, tmp_path):
    monkeypatch.delenv(autopilots.ENV_VAR, raising=False)
    assert autopilots.autopilots_dir() == (autopilots.REPO.parent / "shared" / "autopilots").resolve()
    monkeypatch.setenv(autopilots.ENV_VAR, str(tmp_path))
    assert autopilots.autopilots_dir() == tmp_path.resolve()
    reason = autopilots.missing("px4")
    assert reason and str(tmp_path) in reason and autopilots.ENV_VAR in reason
    with pytest.raises(autopilots.AutopilotError, match="no executable"):
        autopilots.start("arducopter")
    with pytest.raises(ValueError, match="unknown autopilot"):
        autopilots.missing("betaflight")


def test_px4_command_links_are_made_in_the_scratch_dir(tmp_path):
    root = tmp_path / "ap"
    bin_ = root / "px4" / "bin"
    bin_.mkdir(parents=True)
    (bin_ / "px4").write_text("#!/bin/sh\n")
    (bin_ / "px4").chmod(0o755)
    (bin_ / "px4-param").write_text("px4")          # a link copied as a plain file
    (bin_ / "px4-commander").symlink_to("px4")     # a real link
    (bin_ / "px4-alias.sh").write_text("alias x=y\n")
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    exe = autopilots._px4_bin(root, scratch)
    assert exe == scratch / "bin" / "px4"
    for name in ("px4", "px4-param", "px4-commander"):
        assert os.path.realpath(scratch / "bin" / name) == os.path.realpath(bin_ / "px4")
    assert (scratch / "bin" / "px4-alias.sh").read_text() == "alias x=y\n"


def test_parameter_values():
    assert autopilots._param_value(8) == "8"
    assert autopilots._param_value(True) == "1"
    assert autopilots._param_value(0.5) == "0.5"
    with pytest.raises(ValueError):
        autopilots._param_value(float("nan"))
