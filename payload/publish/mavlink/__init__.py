"""MAVLink 2 camera component of the payload (pymavlink), and an autopilot stand-in.

``component.MavlinkCamera`` is what the runner drives; ``messages`` holds the pure encoders,
``selection`` the primary-track rule, ``telemetry`` the GLOBAL_POSITION_INT/ATTITUDE
assembler, ``autopilot`` the stand-in used by tests and the demo. docs/mavlink.md lists the
messages and commands.
"""

from payload.publish.mavlink.component import MavlinkCamera

__all__ = ["MavlinkCamera"]
