"""Regenerate ``tests/golden/fingerprints.json``, the episode fingerprints the golden test compares.

Run only when a behaviour change is intended (say which cases changed and why in the commit):

    python tools/make_golden.py            # rewrite the file
    python tools/make_golden.py --check    # compare, print the differing cases, exit 1 on a difference
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

_CASES = Path(__file__).resolve().parents[1] / "tests" / "golden" / "golden_cases.py"


def _load_cases():
    spec = importlib.util.spec_from_file_location("golden_cases", _CASES)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="print each case with its time")
    parser.add_argument("--check", action="store_true", help="compare with the stored file instead")
    args = parser.parse_args(argv)
    golden = _load_cases()
    current = {}
    for case_id, fn in golden.cases():
        t0 = time.perf_counter()
        current[case_id] = fn()
        if args.verbose:
            print(f"{time.perf_counter() - t0:6.2f} s  {case_id}", flush=True)
    if args.check:
        stored = json.loads(golden.GOLDEN_FILE.read_text())
        bad = sorted(k for k in stored.keys() | current.keys() if stored.get(k) != current.get(k))
        for k in bad:
            now, before = current.get(k) or {}, stored.get(k) or {}
            parts = sorted(p for p in now if before.get(p) != now[p])
            print(f"{k}: {', '.join(parts) or 'missing'}")
        print(f"{len(current) - len(bad)}/{len(current)} cases identical")
        return 1 if bad else 0
    golden.GOLDEN_FILE.write_text(json.dumps(current, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(current)} cases to {golden.GOLDEN_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
