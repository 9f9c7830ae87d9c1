"""``payload score LOG... [--json] [--rows]``: precision/recall per lighting condition."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from payload.errors import PayloadError
from payload.scoring.log import score_logs
from payload.scoring.metrics import format_table


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="payload score", description=__doc__)
    p.add_argument("logs", nargs="+", help="MCAP logs written by 'payload run'")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--rows", action="store_true", help="with --json: include per-window rows")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the scores of ``argv``'s logs; 0 on success, 2 on an unreadable log."""
    args = parse_args(argv)
    try:
        results = score_logs(args.logs)
    except (PayloadError, OSError) as exc:
        print(f"payload score: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({k: r.to_json(rows=args.rows) for k, r in results.items()}, indent=2))
    else:
        print(format_table(results))
    return 0
