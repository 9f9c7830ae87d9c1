"""Print the read speed (Mev/s) of the binary event-file readers on real and synthetic files.

    .venv/bin/python scripts/bench_readers.py [--real-dir DIR] [--events N] [--repeat K] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from payload.sources.formats.bench import bench_readers, default_real_dir, format_table


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real-dir", type=Path, default=default_real_dir(),
                    help="folder of real recordings (default: ../shared/data/real)")
    ap.add_argument("--events", type=int, default=4_000_000,
                    help="events per synthetic file (default 4e6)")
    ap.add_argument("--repeat", type=int, default=3, help="best of K reads (default 3)")
    ap.add_argument("--json", action="store_true", help="print JSON rows instead of a table")
    return ap.parse_args(argv)


def main(args: argparse.Namespace) -> int:
    rows = bench_readers(args.real_dir, args.events, args.repeat)
    print(json.dumps(rows, indent=1) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args()))
