"""`ccrrt audit`: re-check every route a companion's event log says it uploaded.

    ccrrt audit EVENTS.jsonl [--json FILE] [--quiet]

Each upload is re-checked from the log alone (``companion.guidance.audit``): its timing as
uploaded against the route its decision checked, then that route against the obstacles the
decision recorded, with the exact checker and a dense point check, and the zones. Exit status
0 when every upload passes, 1 when one fails, 2 when the log cannot be read (the message names
the line and the field).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from companion.guidance.audit import AuditError, audit_file


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    p = argparse.ArgumentParser(prog=prog or "ccrrt audit", description=__doc__.splitlines()[0])
    p.add_argument("events", metavar="EVENTS.jsonl", help="the companion's event log")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="print only failures and the totals")
    args = p.parse_args(argv)
    try:
        report = audit_file(args.events)
    except AuditError as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
        return 2
    for upload in report.uploads:
        if not (args.quiet and upload.passed):
            print(upload)
    print(report.totals())
    if args.json:
        Path(args.json).write_text(json.dumps(report.summary(), indent=2) + "\n")
    return 1 if report.failed else 0
