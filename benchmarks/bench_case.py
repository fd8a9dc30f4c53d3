"""One bench case, its methods and ablations: what ``strep bench`` runs for it, nothing else.

``strep bench --demos N`` runs the first N demonstrations; isolating one failure needs
one case (e.g. protocol I microwave demo 1, protocol II drawer variant 2). This runs
:func:`strep.bench.runner.run_case_job` on exactly that case, with the methods and
ablations named, appends every trial record to ``--out`` (the bench's
``trials.partial.jsonl`` format, so ``strep bench --from-results`` can render it) and
prints one line per trial: method, ablation, success, failure kind, reasons.

    .venv/bin/python benchmarks/bench_case.py -p I -t microwave_opening --demo 1 \
        -m novaflow -a twin-plain --out /tmp/case.jsonl
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-p", "--protocol", default="I", choices=("I", "II"))
    ap.add_argument("-t", "--task", required=True)
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--variant", type=int, default=None, help="default: 0 (I), 1 (II)")
    ap.add_argument("-m", "--method", action="append", default=None)
    ap.add_argument("-a", "--ablation", action="append", default=[])
    ap.add_argument("--no-base", action="store_true", help="run only the ablations")
    ap.add_argument("--tracker", default="dense")
    ap.add_argument(
        "--flow",
        default="synthetic",
        choices=("synthetic", "tracked"),
        help="the source flow: the world's tracker model or the classical tracker (docs/track.md)",
    )
    ap.add_argument("--out", type=Path, required=True, help="jsonl file the records go to")
    args = ap.parse_args()

    from strep.bench.runner import ABLATIONS, CaseJob, run_case_job

    for name in args.ablation:
        if name not in ABLATIONS:
            raise SystemExit(f"unknown ablation {name!r}; known: {', '.join(ABLATIONS)}")
    variant = args.variant if args.variant is not None else (0 if args.protocol == "I" else 1)
    default = ("strep", "novaflow", "dream2flow") if args.protocol == "I" else ("strep",)
    methods = tuple(args.method) if args.method else default
    with tempfile.TemporaryDirectory(prefix="bench_case_") as work:
        job = CaseJob(
            args.protocol,
            args.task,
            args.demo,
            variant,
            None,
            methods,
            args.protocol == "I",
            work,
            tracker=args.tracker,
            flow=args.flow,
            ablations=tuple(args.ablation),
            base=not args.no_base,
        )
        start = time.process_time()
        records = run_case_job(job)
        cpu = time.process_time() - start
    with args.out.open("a", encoding="utf-8") as fh:
        for rec in records:
            fh.write(json.dumps(rec) + "\n")
    for rec in records:
        verdict = "pass" if rec["success"] else f"FAIL ({rec['failure']})"
        twin = rec["info"].get("twin", "-")
        print(
            f"{rec['method']:10s} {rec['ablation'] or '(own)':22s} twin={twin:7s} {verdict}: "
            + "; ".join(rec["reasons"])[:300]
        )
    print(f"{job.name}: {len(records)} trials, {cpu:.0f} CPU-s in this process")


if __name__ == "__main__":
    main()
