"""One protocol-I case of the bench (``strep.bench.runner.run_case_job``), e.g. demo 2 alone.

``strep bench --demos N`` runs the first N demonstrations; this runs one::

    python benchmarks/protocol_case.py apple_placement 2 --tracker object-only -m strep -o /tmp/case

Prints one line per method (success, failure kind, reasons) and writes the trial records
to ``OUT/TASK_dDEMO_TRACKER.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    from strep.bench.runner import CaseJob, run_case_job

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("demo", type=int)
    ap.add_argument("--tracker", default="dense")
    ap.add_argument("-m", "--method", action="append", default=None)
    ap.add_argument("-o", "--out", type=Path, default=Path("/tmp/protocol_case"))
    args = ap.parse_args()
    methods = tuple(args.method or ("strep", "novaflow", "dream2flow"))
    args.out.mkdir(parents=True, exist_ok=True)
    job = CaseJob(
        "I", args.task, args.demo, 0, None, methods, True, str(args.out), tracker=args.tracker
    )
    records = run_case_job(job)
    for t in records:
        print(t["method"], t["success"], t["failure"], t["reasons"][:3], flush=True)
    dest = args.out / f"{args.task}_d{args.demo}_{args.tracker}.json"
    dest.write_text(json.dumps(records, indent=1, default=str))


if __name__ == "__main__":
    main()
