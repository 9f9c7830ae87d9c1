"""Rewrite a damaged log (cut by a crash, or with a bad chunk) into a valid MCAP file.

Everything before the first damage is copied (metadata, schemas, channels, messages, with
their original times); nothing after it is, because a reader cannot tell where the next
intact record starts without guessing. ``payload recover`` (issue 6) exposes this.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from payload.errors import PayloadError
from payload.recording import channels as ch
from payload.recording._event_codec import EventCodecError, decode_header
from payload.recording.reader import LogReader


@dataclass(frozen=True)
class RecoverReport:
    messages: int
    events: int
    damage_offset: int | None  # byte offset in ``src`` where copying stopped; None = intact
    damage: str | None
    topics: dict[str, int] = field(default_factory=dict)  # messages kept per topic
    chunks: int = 0  # complete chunks copied
    t_first_us: int | None = None  # stream time span of the kept messages (log_time)
    t_last_us: int | None = None
    src_bytes: int = 0

    @property
    def was_damaged(self) -> bool:
        return self.damage_offset is not None


def recover(src: str | Path, dst: str | Path,
            compression: CompressionType = CompressionType.LZ4) -> RecoverReport:
    """Copy every readable record of ``src`` into a new, finalised ``dst``.

    :raises CorruptFileError: when ``src`` is not a payload log at all (bad magic, no metadata).
    :raises PayloadError: when ``dst`` is ``src`` (the same path, a link to it).
    """
    reader = LogReader(src, strict=False, follow_segments=False)
    # opening dst truncates it before a byte of src is copied: recover(p, p) left 80 bytes
    if os.path.exists(dst) and os.path.samefile(src, dst):
        raise PayloadError(f"{dst}: the output must not overwrite the damaged input")
    topics: dict[str, int] = {}
    chan_topic: dict[int, str] = {}
    t_lo: int | None = None
    t_hi: int | None = None
    n_msg = 0
    n_ev = 0
    schema_ids: dict[int, int] = {}
    chan_ids: dict[int, int] = {}
    with open(dst, "wb") as fh:
        w = Writer(fh, compression=compression)
        w.start(profile=ch.PROFILE, library=ch.LIBRARY + " (recovered)")
        ev_channels: set[int] = set()
        for kind, rec in reader.iter_raw():
            if kind == "metadata" and isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
            # an id seen before is the summary section's copy (a file's ids are unique):
            # registered again, every topic of the recovered log appeared twice
            elif kind == "schema" and isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif kind == "channel" and isinstance(rec, Channel) and rec.id not in chan_ids:
                chan_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata))
                chan_topic[rec.id] = rec.topic
                if rec.topic == ch.EVENTS_TOPIC:
                    ev_channels.add(rec.id)
            elif kind == "message" and isinstance(rec, Message):
                w.add_message(chan_ids[rec.channel_id], rec.log_time, rec.data,
                              rec.publish_time, rec.sequence)
                n_msg += 1
                topic = chan_topic[rec.channel_id]
                topics[topic] = topics.get(topic, 0) + 1
                t_lo = rec.log_time if t_lo is None else min(t_lo, rec.log_time)
                t_hi = rec.log_time if t_hi is None else max(t_hi, rec.log_time)
                if rec.channel_id in ev_channels:
                    try:
                        n_ev += decode_header(rec.data)[3]
                    except EventCodecError:
                        pass  # copied as is; LogReader reports it when read
        w.finish()
    dmg = reader.damage
    n_chunks = reader.chunks_read
    return RecoverReport(n_msg, n_ev, dmg.offset if dmg else None, dmg.reason if dmg else None,
                         topics, n_chunks, None if t_lo is None else t_lo // 1000,
                         None if t_hi is None else t_hi // 1000, Path(src).stat().st_size)
