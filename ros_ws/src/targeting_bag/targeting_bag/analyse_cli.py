"""``scripts/analyse BAG [--out DIR] [--json]``: analyse a recorded targeting run.

Prints the summary table with the truth check (or, with ``--json``, the numbers as JSON)
and writes PNG plots, a self-contained HTML report and ``analysis.json`` into the output
folder. Exit status: 0 when
the bag was analysed (also when it was cut short, which is said), 1 when it cannot be read
(one line on stderr, no traceback), 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import pathlib
import sys


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scripts/analyse",
        description="Analyse a recorded targeting run (rosbag2/MCAP bag written by /recorder): "
                    "per goal its status, iterations, the error per iteration as the tracker "
                    "saw it with its confidence bounds, the tracker frames measured, the true "
                    "error from the ground truth, the injected N^theta and the calibration in "
                    "force, and the truth check (is every CONVERGED goal truly within "
                    "tolerance?); with a registration in the bag, its fiducials and residuals and per "
                    "plan trajectory the predicted TRE, the total target error bound and, from the "
                    "ground truth, the true TRE and true total target error; prints a summary table "
                    "and writes plots, an HTML report and analysis.json.")
    parser.add_argument("bag", type=pathlib.Path, help="bag directory (or its .mcap file)")
    parser.add_argument("--out", type=pathlib.Path, default=None, metavar="DIR",
                        help="folder for the report (default: BAG_analysis next to the bag)")
    parser.add_argument("--json", action="store_true",
                        help="print the numbers as JSON on stdout instead of the table")
    parser.add_argument("--scene", type=pathlib.Path, default=None, metavar="YAML",
                        help="scene file with the true frames (default: tracker_sim's default scene)")
    parser.add_argument("--no-report", action="store_true",
                        help="do not write plots, HTML or JSON files (table / --json output only)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except KeyboardInterrupt:
        print("analyse: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the contract is one line, never a traceback
        from targeting_bag.bagfile import BagError

        text = " ".join(str(exc).split()) or type(exc).__name__
        if not isinstance(exc, BagError):
            text = f"cannot analyse {args.bag}: {type(exc).__name__}: {text}"
        print(f"analyse: error: {text}", file=sys.stderr)
        return 1


def _run(args) -> int:
    from targeting_bag import analysis
    from targeting_bag.bagfile import BagError

    scene, note = None, ""
    try:
        scene = analysis.load_scene_truth(args.scene)
    except BagError as exc:
        if args.scene is not None:
            raise
        note = str(exc)
    result = analysis.analyse_bag(args.bag, scene=scene, scene_note=note)
    files = {}
    if not args.no_report:
        from targeting_bag import report

        bag = args.bag.resolve()
        out = args.out if args.out is not None else bag.parent / f"{bag.stem if bag.is_file() else bag.name}_analysis"
        files = report.write_report(result, out)
    if args.json:
        print(analysis.to_json(result))
    else:
        print(analysis.summary_table(result))
        if files:
            plots = ", ".join(f.name for f in files.values() if f.suffix == ".png")
            print(f"report: {files['html']}  (plots: {plots}; numbers: {files['json'].name})")
    if result.cut_short:
        print(f"analyse: warning: bag cut short ({result.cut_short_reason})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
