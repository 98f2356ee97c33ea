"""Did the Stretch's gripper close on the object? Judged from where the fingers stopped and how hard they press.

stretch_body's gripper has no grasp sensor, and a gripper that ignores a command (runstopped,
uncalibrated, unpowered) simply stops where it was: "the fingers stopped" alone would count
that as a grip. So a grip holds only if the fingers moved, stopped short of the squeeze
target at about the object's width, and load the servo.
"""

from __future__ import annotations

GRIP_SQUEEZE_M = 0.01
"""A grip commands this much less than the object's width, so the fingers press on it."""
GRIP_MIN_TRAVEL_M = 0.005
"""A grip whose fingers moved less than this did not close at all."""
GRIP_WIDTH_TOLERANCE_M = 0.02
"""Fingers that stopped this close to the object's width stopped on the object."""
GRIP_SHORT_OF_TARGET_M = 0.0025
"""Fingers stopped at least this far short of the squeeze target: something held them open."""
GRIP_MIN_EFFORT_PCT = 5.0
"""Fingers pressing on an object load the servo at least this much (stretch_body's effort, % of maximum)."""


def grip_verdict(name: str, start_m: float, aperture_m: float, target_m: float, width_m: float,
                 effort_pct: float) -> str | None:
    """None if the stopped fingers hold the object, else "gripper did not close on NAME: why (...)"."""
    moved = start_m - aperture_m >= GRIP_MIN_TRAVEL_M
    short_of_target = aperture_m > target_m + GRIP_SHORT_OF_TARGET_M
    at_width = abs(aperture_m - width_m) <= GRIP_WIDTH_TOLERANCE_M
    if moved and short_of_target and at_width and effort_pct >= GRIP_MIN_EFFORT_PCT:
        return None
    if not moved:
        why = "the fingers did not move"
    elif not short_of_target:
        why = "they closed past its width"
    elif not at_width:
        why = f"they stopped at {aperture_m:.3f} m, not at its width"
    else:
        why = f"no grip force (effort {effort_pct:.0f} %)"
    return (f"gripper did not close on {name}: {why} "
            f"(from {start_m:.3f} m to {aperture_m:.3f} m, object {width_m:.3f} m wide)")
