"""Keep-in-view guidance (opt-in): the primary intruder's ground fix turned into autopilot
commands that keep it in the camera's view, behind an operator start/stop protocol and safety
gates (DESIGN.md section 6, seed 001). Pure logic: the MAVLink camera component carries it."""

from payload.guidance.keep_in_view import (
    CommandKind,
    GuidanceCommand,
    KeepInView,
    VehicleState,
)
from payload.guidance.rules import Zone, image_zone

__all__ = ["CommandKind", "GuidanceCommand", "KeepInView", "VehicleState", "Zone", "image_zone"]
