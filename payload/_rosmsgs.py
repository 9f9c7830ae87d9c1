"""One rosbags typestore builder for the project's two ROS users: the bag reader (event
messages on Humble) and the ROS 2 publisher (vision_msgs on Jazzy)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def make_typestore(store_name: str, msg_defs: Mapping[str, str]) -> Any:
    """rosbags' typestore ``store_name`` (a ``rosbags.typesys.Stores`` member name, e.g.
    ``"ROS2_JAZZY"``) with the ``.msg`` definitions ``msg_defs`` (type name -> text)
    registered on top."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores[store_name])
    types: dict[str, Any] = {}
    for name, text in msg_defs.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store
