"""CPU seconds spent in chosen functions during one ``strep`` command, run in-process.

    python benchmarks/bench_function_cpu.py --funcs MOD:FUNC,MOD:FUNC,... -- ARGS...

e.g. ``--funcs strep.stages.compile:ground,strep.grounding.occupancy:scene_occupancy --
compile SKILL SCENE -o OUT --json --no-plots``. Each function is replaced, in its
module, by a wrapper that adds up ``time.process_time`` over its calls (callers that
import it by name after the wrapping see the wrapper; a name bound earlier does not),
then ``strep.cli.main`` runs with ARGS. Printed on stderr: the CPU seconds and call
counts per function, the CPU of importing ``strep.cli`` and of the modules named, and
the process's total. CPU of forked candidate workers is not included.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import sys
import time
from typing import Any

T0 = time.process_time()


def _wrap(acc: dict[str, tuple[int, float]], modname: str, fname: str) -> None:
    module = importlib.import_module(modname)
    f = getattr(module, fname)

    @functools.wraps(f)
    def timed(*args: Any, **kwargs: Any) -> Any:
        c = time.process_time()
        try:
            return f(*args, **kwargs)
        finally:
            n, s = acc.get(f"{modname}.{fname}", (0, 0.0))
            acc[f"{modname}.{fname}"] = (n + 1, s + time.process_time() - c)

    setattr(module, fname, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--funcs", required=True, help="MOD:FUNC,... to time")
    ap.add_argument("args", nargs=argparse.REMAINDER, help="the strep command's arguments")
    a = ap.parse_args()
    args = a.args[1:] if a.args[:1] == ["--"] else a.args
    c = time.process_time()
    import strep.cli

    t_cli = time.process_time() - c
    acc: dict[str, tuple[int, float]] = {}
    c = time.process_time()
    for item in a.funcs.split(","):
        modname, fname = item.split(":")
        _wrap(acc, modname, fname)
    t_mods = time.process_time() - c
    sys.argv = ["strep", *args]
    with contextlib.suppress(SystemExit):
        strep.cli.main()
    total = time.process_time() - T0
    print(
        f"import strep.cli {t_cli:.3f} s; the named modules {t_mods:.3f} s; "
        f"process {total:.3f} s CPU",
        file=sys.stderr,
    )
    for name, (n, s) in sorted(acc.items(), key=lambda kv: -kv[1][1]):
        print(f"{s:7.3f} s {n:4d}x {name}", file=sys.stderr)


if __name__ == "__main__":
    main()
