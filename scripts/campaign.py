"""Evaluation campaign and report (same as ``payload evaluate``).

    .venv/bin/python scripts/campaign.py --quick          # ~1 min smoke run
    .venv/bin/python scripts/campaign.py                  # ~10 min: docs/evaluation/report.md

Simulated day / night / dynamic flights across seeds, motion levels and vibration levels, plus
the baselines (APM -> background-activity filter; no corner support), each run by
``payload run`` into an MCAP log and scored by ``payload score``'s code.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from payload.evaluation.campaign_cli import parse_args, run


def main(argv: Sequence[str] | None = None) -> int:
    return run(parse_args(argv), command="scripts/campaign.py")


if __name__ == "__main__":
    sys.exit(main())
