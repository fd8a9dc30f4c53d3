"""Tally the bad-input corpus against whichever ``strep`` is importable (a report, not a test).

Usage (see docs/reliability.md)::

    strep world bottle_placement -o /tmp/case --variant 1
    python tests/reliability/tally_corpus.py /tmp/case            # this tree
    git archive b548e96 | tar -x -C /tmp/orig                      # the code before issue 15
    PYTHONPATH=/tmp/orig python tests/reliability/tally_corpus.py /tmp/case

Prints one line per case (``ok``: exit 2 naming the input; ``exit3``; ``exit0``;
``exitN-unnamed``: exit N without naming it) and the totals.
"""

from __future__ import annotations

import collections
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from reliability_corpus import CASES
from reliability_support import make_good, run_cli


def main(case: Path) -> dict[str, int]:
    import strep

    print("strep from", strep.__file__, flush=True)
    base = Path(tempfile.mkdtemp(prefix="strep-tally-"))
    try:
        good = make_good(base / "good", case)
        tally: collections.Counter[str] = collections.Counter()
        for c in CASES:
            g = good.copy(base / "case")
            argv, named = c.make(g)
            rc, out, err = run_cli(*argv)
            text = out + err
            if rc == 2 and str(named) in text and "Traceback" not in text:
                kind = "ok"
            elif rc in (0, 3):
                kind = f"exit{rc}"
            else:
                kind = f"exit{rc}-unnamed"
            tally[kind] += 1
            print(c.id, kind, flush=True)
            shutil.rmtree(base / "case", ignore_errors=True)
        print(dict(tally))
        return dict(tally)
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
