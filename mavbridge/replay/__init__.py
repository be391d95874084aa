"""Offline replay: the core stepped over logged samples exactly as the bridge's loop would.

One module per job: :mod:`.engine` (:class:`ReplayEngine`, the timing rule, :func:`replay`),
:mod:`.steps` (the :class:`Steps` record), :mod:`.setpoints` (the bridge's setpoint mapping on
arrays), :mod:`.reference` (the reference made of the log's own position target),
:mod:`.compare` (ours against their targets), :mod:`.writers` (the CSV and tlog outputs).
"""
from __future__ import annotations

from .compare import compare_targets, measured_as_targets
from .engine import ReplayEngine, replay
from .reference import target_reference
from .setpoints import attitude_setpoints
from .steps import Steps
from .writers import (CSV_COLUMNS, OutputWriter, encode_setpoints, format_csv_rows, write_csv,
                      write_setpoint_tlog)

__all__ = ["ReplayEngine", "Steps", "attitude_setpoints", "compare_targets", "measured_as_targets",
           "replay", "target_reference", "CSV_COLUMNS", "format_csv_rows", "encode_setpoints",
           "OutputWriter", "write_csv", "write_setpoint_tlog"]
