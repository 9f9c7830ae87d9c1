"""What the payload tells the world: zenoh messages and publisher, alert rules (and, in
``mavlink/``, the MAVLink camera component).

Kept import-light on purpose: ``payload.publish.messages`` and ``payload.publish.alerts`` are
pure Python; ``payload.publish.zenoh_pub`` imports zenoh only when used.
"""
