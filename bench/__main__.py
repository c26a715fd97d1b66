"""Run every benchmark and print one table: ``python -m bench [--quick] [--only NAME]``."""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time

CHILD = ("import json, dataclasses, importlib;"
         "m = importlib.import_module('bench.{name}');"
         "rows = m.run(quick={quick});"
         "print('\\x1eROWS' + json.dumps([dataclasses.asdict(r) for r in rows],"
         " default=lambda o: o.item() if hasattr(o, 'item') else str(o)))")
"""The program of one benchmark's process: its rows as JSON on a line marked by \\x1e."""


def main() -> int:
    parser = argparse.ArgumentParser(prog="make bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller workloads (for a quick look)")
    parser.add_argument("--only", action="append", default=[],
                        help="run only benchmarks whose module name contains this (repeatable)")
    parser.add_argument("--json", type=pathlib.Path, help="also write the rows as JSON here")
    args = parser.parse_args()

    here = pathlib.Path(__file__).parent
    modules = sorted(p.stem for p in here.glob("bench_*.py"))
    if args.only:
        modules = [m for m in modules if any(s in m for s in args.only)]
    rows, failures = [], []
    for name in modules:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        start = time.perf_counter()
        try:
            # Each benchmark in its own process: peak-memory figures stay per benchmark.
            out = subprocess.run([sys.executable, "-c", CHILD.format(name=name, quick=args.quick)],
                                 cwd=here.parent, capture_output=True, text=True, check=False)
            marker = [line for line in out.stdout.split("\n") if line.startswith("\x1eROWS")]
            if out.returncode != 0 or not marker:
                errors = [ln for ln in out.stderr.splitlines() if ln.strip() and not ln.startswith("[INFO]")]
                raise RuntimeError(f"exit code {out.returncode}: " + (" | ".join(errors[-6:]) or "no rows"))
            rows += json.loads(marker[-1][5:])
        except Exception as exc:  # a broken benchmark is reported, the others still run
            failures.append((name, str(exc)))
        print(f"  {name} took {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)

    headers = ["benchmark", "metric", "value", "unit", "target", "met", "note"]
    table = [[r["benchmark"], r["metric"], f"{r['value']:.4g}", r["unit"], r["target"],
              {True: "yes", False: "NO", None: ""}[r["met"]], r["note"]] for r in rows]
    widths = [max(len(h), *(len(row[i]) for row in table)) if table else len(h) for i, h in enumerate(headers)]
    print(" | ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)))
    print("-+-".join("-" * w for w in widths))
    for row in table:
        print(" | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))
    for name, err in failures:
        print(f"FAILED {name}: {err}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
