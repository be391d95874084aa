"""How a flight ended, told truthfully: one outcome, one exit code.

``judge`` names the outcome from facts the bridge checked (HEARTBEAT armed flag, telemetry
near the ground), never from what it intended. In order of precedence:

================  ====  ==========================================================================
outcome           exit  when
================  ====  ==========================================================================
aborted           4     stopped before take-off, or a stop request (SIGINT/SIGTERM) handed the
                        vehicle to the autopilot, which landed it and disarmed (gently), or a
                        second stop request ended the bridge while the autopilot was landing it
lost-link         7     the vehicle's HEARTBEAT stopped during the hand-over: the bridge exited,
                        relying on the autopilot's own offboard-loss failsafe
disarm-refused    6     the vehicle was still armed when the bridge gave up
hard-landing      8     disarmed, but the touchdown was not gentle (the largest descent speed of
                        the last 0.5 s of the last descent, :func:`mavbridge.outcome_check.touchdown_speed`,
                        >= ``GENTLE_MPS``), or, after a normal flight, was not observed
                        (after a failsafe without position telemetry it cannot be: the JSON's
                        ``touchdown_speed_mps`` is then null)
diverged          5     the estimate left the loop's bounds (tracking error, tilt) or the core
                        refused its input; the autopilot landed it
failsafe-landed   3     any other failsafe (stale or implausible telemetry, a second controller,
                        the autopilot leaving the offboard mode, a plan that ended in the air);
                        the autopilot landed it and disarmed
landed            0     the plan was flown, the disarm was confirmed, the touchdown was gentle
================  ====  ==========================================================================

Exit code 2 is a user error (bad option, file, reference or a vehicle that refused control before
take-off), 1 an internal error; both still write the metrics JSON.
"""
from __future__ import annotations

__all__ = ["EXIT_CODES", "GENTLE_MPS", "judge", "exit_code"]

EXIT_CODES = {"landed": 0, "error": 1, "failsafe-landed": 3, "aborted": 4, "diverged": 5,
              "disarm-refused": 6, "lost-link": 7, "hard-landing": 8}

#: largest descent speed near the ground of a gentle touchdown, m/s
GENTLE_MPS = 1.0


def judge(res) -> str:
    """The outcome of a :class:`mavbridge.bridge.FlightResult` (module docstring)."""
    if not res.took_off or res.user_exit:  # a second stop request: the user left the autopilot
        return "aborted"                     # in control before it had disarmed
    if res.link_lost:
        return "lost-link"
    if not res.disarmed:
        return "disarm-refused"
    ts = res.touchdown_speed
    kind = res.failsafe_kind
    if (ts is None and not kind) or (ts is not None and ts >= GENTLE_MPS):
        return "hard-landing"
    if kind == "stop":
        return "aborted"
    if kind in ("diverged", "refused"):
        return "diverged"
    if kind:
        return "failsafe-landed"
    return "landed"


def exit_code(outcome: str) -> int:
    """The process exit code of an outcome (1 for an unknown one)."""
    return EXIT_CODES.get(outcome, 1)
