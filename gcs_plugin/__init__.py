"""Ground-station side: MAVProxy module and zenoh ground app (issue 8)."""
