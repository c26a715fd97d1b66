"""``scripts/sweep``: the batch robustness study, or with ``--graph`` the paper's experiments
through the node graph.

The dispatch sits here, in the top package, so that the batch study
(:mod:`targeting_study.sweep_cli`) never imports the launcher: this module adds the graph's
options (:func:`targeting_bringup.graph_protocol.add_arguments`) to the batch parser, and
hands a ``--graph`` run to :mod:`targeting_bringup.graph_runner` (imported only then: it needs
ROS), everything else to :func:`targeting_study.sweep_cli.run`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from targeting_bringup import graph_protocol
from targeting_study import sweep_cli

GRAPH_MODE = """``--graph``: the paper's experimental protocol (Table 2, "experiments" column) through
the node graph with tracker noise and robot error, one recorded bag per repeat, analysed from
the bags and set beside the batch simulation; writes summary.json, cases.csv, the figures and
report.html (options: 'graph experiment' below)."""


def build_parser() -> argparse.ArgumentParser:
    """The batch study's parser with the graph experiment's options."""
    parser = sweep_cli.build_parser()
    parser.description += "\n\n" + GRAPH_MODE
    graph_protocol.add_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``scripts/sweep`` with ``argv``; the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    study = sweep_cli.check_args(parser, args)
    if not args.graph:
        return sweep_cli.run(args, study)
    if args.paper or args.grid:
        parser.error("argument --graph: not allowed with argument " + ("--paper" if args.paper else "--grid"))
    from targeting_bringup import graph_runner  # ROS: only for a graph run

    return graph_runner.run(args, study)


if __name__ == "__main__":
    sys.exit(main())
