"""``payload recover BROKEN OUT``: rewrite a log cut by a crash into a valid MCAP file.

Prints what was kept (messages per topic, events, chunks, stream-time span) and where the
damage was (byte offset and reason). Exit codes: 0 written (damaged or not), 2 on an error
(not a payload log, unreadable input, OUT equal to BROKEN, OUT already there without
``--force``). The log is written next to OUT under a temporary name and renamed when
complete, so a failed recovery leaves no partial OUT and never half-replaces an old one.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from payload._files import replaced_when_complete
from payload.errors import PayloadError
from payload.recording.recover import RecoverReport, recover


def add_recover_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("broken", type=Path, help="damaged .mcap log (e.g. cut by kill -9)")
    parser.add_argument("out", type=Path, help="where to write the recovered, finalised log")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--force", action="store_true",
                        help="replace OUT if it exists (e.g. an earlier recovery)")


def report_json(r: RecoverReport, src: Path, dst: Path) -> dict[str, object]:
    return {"src": str(src), "dst": str(dst), "damaged": r.was_damaged,
            "damage_offset": r.damage_offset, "damage": r.damage, "src_bytes": r.src_bytes,
            "messages": r.messages, "events": r.events, "chunks": r.chunks,
            "topics": r.topics, "t_first_us": r.t_first_us, "t_last_us": r.t_last_us}


def report_text(r: RecoverReport, src: Path, dst: Path) -> str:
    span = ("no messages" if r.t_first_us is None or r.t_last_us is None else
            f"stream time {r.t_first_us / 1e6:.3f} s .. {r.t_last_us / 1e6:.3f} s")
    lines = [f"kept        {r.messages:,} messages ({r.events:,} events) in {r.chunks} "
             f"chunks, {span}"]
    lines += [f"  {topic:<22} {n:,}" for topic, n in sorted(r.topics.items())]
    if r.was_damaged:
        lines.append(f"damage      at byte {r.damage_offset:,} of {r.src_bytes:,} "
                     f"({r.src_bytes - (r.damage_offset or 0):,} bytes dropped): {r.damage}")
    else:
        lines.append("damage      none: the input was a complete log")
    lines.append(f"wrote       {dst}")
    return "\n".join(lines)


def run_recover(src: Path, dst: Path, as_json: bool = False, force: bool = False) -> int:
    """Recover ``src`` into ``dst`` and print the report; the exit code."""
    if src.resolve() == dst.resolve():
        raise PayloadError(f"{dst}: the output must not overwrite the damaged input")
    if dst.exists() and not force:
        raise PayloadError(f"{dst} already exists (an earlier recovery, or another flight's "
                           "log): choose another OUT, or --force to replace it")
    try:
        with replaced_when_complete(dst, "recovering", inputs=(src,)) as part:
            r = recover(src, part)
    except OSError as exc:  # the output cannot be written (the input's errors are named)
        raise PayloadError(f"{dst}: cannot write the recovered log: {exc}") from exc
    print(json.dumps(report_json(r, src, dst)) if as_json else report_text(r, src, dst))
    return 0


def recover_main(argv: Sequence[str] | None = None) -> int:
    """``payload recover`` as a standalone entry point (argv without the program name)."""
    parser = argparse.ArgumentParser(prog="payload recover", description=__doc__.splitlines()[0])
    add_recover_args(parser)
    args = parser.parse_args(argv)
    try:
        return run_recover(args.broken, args.out, args.json, args.force)
    except PayloadError as exc:
        print(f"payload recover: error: {exc}", file=sys.stderr)
        return 2
