"""One exception hierarchy for the whole payload, rooted at :class:`PayloadError`.

Callers that only want to report a failure catch ``PayloadError``; the subclasses say which
part failed so that the CLI can print a one-line message instead of a traceback.
"""

from __future__ import annotations


class PayloadError(Exception):
    """Base of every error the payload raises on purpose."""


class ConfigError(PayloadError):
    """A configuration value is unknown, of the wrong type or out of range.

    :param key: dotted key of the offending value, e.g. ``"sim.vibration_hz"``.
    :param message: what is wrong and what is allowed.
    """

    what = "config key"  # how the message names ``key``

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.detail = message
        super().__init__(f"{self.what} '{key}': {message}")


class ConfigFileError(ConfigError):
    """The configuration file itself is missing, unreadable or not valid TOML (``key`` holds
    its path)."""

    what = "config file"


class SourceError(PayloadError):
    """An event source cannot be opened or read."""


class UnsupportedFormatError(SourceError):
    """The input's format is not one the payload reads."""

    def __init__(self, path: str, supported: list[str],
                 what: str = "unknown event-file format") -> None:
        self.path = path
        self.supported = supported
        super().__init__(f"{path}: {what}; supported formats: {', '.join(supported)}")


class CorruptFileError(SourceError):
    """A file is damaged. Every event before ``offset`` has already been yielded.

    :param path: the file.
    :param offset: byte offset (or record index, see ``unit``) where the damage was found.
    :param reason: what was found there.
    """

    def __init__(self, path: str, offset: int, reason: str, unit: str = "byte") -> None:
        self.path = path
        self.offset = offset
        self.reason = reason
        self.unit = unit
        super().__init__(f"{path}: corrupt or truncated at {unit} {offset}: {reason}")


class CameraError(SourceError):
    """The live camera is missing, cannot be opened or disconnected."""


class RecorderError(PayloadError):
    """The MCAP recorder cannot write (disk full, permission, closed)."""


class PublishError(PayloadError):
    """A publisher (zenoh, MAVLink) cannot be set up."""
