"""Benchmarks of keyhole-targeting: ``make bench`` runs every ``bench/bench_*.py``.

Each module defines ``run(quick: bool) -> list[Row]``. Targets are checked and shown but a
benchmark never fails the build: speed is reported, not asserted (see README). The graph
benchmarks run their nodes through the tests' harness, test/graph_harness.py.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "test"))
