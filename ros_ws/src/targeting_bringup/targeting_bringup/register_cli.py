"""``scripts/register FIDUCIALS.mrk.json``: register the planning images to the patient (DESIGN.md §10).

Loads the fiducials as localised on the images (a Slicer Fiducial markups file; the imaging
FLE from the file or --image-fle-mm), pivot-calibrates the pointer (/registration/pivot_calibrate;
--skip-pivot keeps the tip the node has), has each fiducial touched with it
(/registration/touch) and computes and publishes the registration (/registration/compute:
/registration/result and patient_drf -> image on /tf_static). With /tracker_sim on the graph
its simulated hand holds the pointer (hand_mode pivot, then touch with hand_fiducial NAME, then
away); otherwise a person does, prompted on the terminal ("touch F3, then press Enter").

Prints the FRE, the residual of each fiducial, the FLE used (imaging and touching combined) and
the outlier test's finding; --json writes fre_mm, residuals_mm (name -> mm), patient_T_image
(4x4, mm), pointer_t_tip_mm, fle_mm, image_fle_mm, fle_from_fre_mm and outlier (null when clean).
Exit 0 registered and clean, 1 registered (and published) with an outlier named, 2 failed
(bad file or options, no graph, pivot, touch or registration refused).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from collections.abc import Callable

import numpy as np
from ament_index_python.packages import get_package_share_directory

from registration.errors import RegistrationError  # not via solvers: a CLI need not load scipy.stats
from targeting_core import contract
from targeting_core import markups as mk
from targeting_core.ros_client import GraphClient, GraphError
from targeting_core.ros_conversions import pose_msg_to_matrix
from targeting_interfaces.action import PivotCalibrate
from targeting_interfaces.srv import ComputeRegistration, TouchFiducial

EXIT_CLEAN, EXIT_OUTLIER, EXIT_FAILED = 0, 1, 2
REPLY_S = 30.0
"""How long a pivot or touch may take beyond its own window before the client gives up [s]."""
PROGRESS_S = 1.0
"""Pivot progress is printed this often [s]."""
SIM_DISCOVERY_S = 3.0
"""How long the script looks for /tracker_sim before it prompts a person instead [s]."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scripts/register", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("fiducials", type=pathlib.Path, nargs="?", default=None,
                        help="the fiducials on the images (Slicer .mrk.json; default: the phantom's, "
                             "registration/config/phantom_fiducials.mrk.json)")
    parser.add_argument("--json", type=pathlib.Path, default=None, metavar="OUT", help="write the result here")
    parser.add_argument("--image-fle-mm", type=float, default=None, metavar="F",
                        help="RMS 3-D localisation error of the fiducials on the images [mm] (default: the "
                             "file's 'fiducial localization error' measurement; one of the two is needed)")
    parser.add_argument("--skip-pivot", action="store_true",
                        help="keep the pointer tip /registration has (an earlier pivot, or its pointer_tip_mm)")
    parser.add_argument("--pivot-duration-s", type=float, default=0.0,
                        help="pivot calibration window [s] (default: the node's pivot_duration_s)")
    parser.add_argument("--touch-duration-s", type=float, default=0.0,
                        help="averaging window of each touch [s] (default: the node's touch_duration_s)")
    parser.add_argument("--attempts", type=int, default=3, help="tries per touch before giving up (default 3)")
    parser.add_argument("--server-timeout", type=float, default=10.0,
                        help="wait this long for /registration (default 10 s)")
    return parser


def default_fiducials_path() -> pathlib.Path:
    """The default scene's phantom fiducials as localised on its images (the registration package's config)."""
    return pathlib.Path(get_package_share_directory("registration")) / "config" / "phantom_fiducials.mrk.json"


def image_fle_mm(fiducials: mk.FiducialSet, option: float | None) -> float:
    """The imaging FLE: the option, else the file's; RegistrationError when neither states one."""
    value = option if option is not None else fiducials.fle_mm
    if value is None:
        raise RegistrationError(f"{fiducials.path}: states no imaging FLE (no 'fiducial localization error' "
                                "measurement): give --image-fle-mm")
    if not (math.isfinite(value) and value >= 0.0):
        raise RegistrationError(f"the imaging FLE must be finite and >= 0 mm, got {value}")
    return float(value)


def check_options(args: argparse.Namespace) -> None:
    """RegistrationError naming the first option that cannot work."""
    for name in ("pivot_duration_s", "touch_duration_s", "server_timeout"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise RegistrationError(f"--{name.replace('_', '-')} must be finite and >= 0, got {value}")
    if args.attempts < 1:
        raise RegistrationError(f"--attempts must be >= 1, got {args.attempts}")


# ------------------------------------------------------------------------------------ the hand


class SimulatedHand:
    """tracker_sim's hand, told through its parameters what to do with the pointer."""

    def __init__(self, client: GraphClient) -> None:
        self.client = client

    def pivot(self) -> None:
        self.client.set_parameters("tracker_sim", {"hand_mode": "pivot"})

    def touch(self, name: str) -> None:
        self.client.set_parameters("tracker_sim", {"hand_mode": "touch", "hand_fiducial": name})

    def away(self) -> None:
        self.client.set_parameters("tracker_sim", {"hand_mode": "away"})


class PersonHand:
    """A person holding the pointer, prompted on the terminal."""

    def __init__(self, ask: Callable[[str], str] = input) -> None:
        self.ask = ask

    def _prompt(self, text: str) -> None:
        try:
            self.ask(f"{text}, then press Enter ")
        except EOFError:
            raise RegistrationError(f"no answer on the terminal to: {text}") from None

    def pivot(self) -> None:
        self._prompt("put the pointer's tip in the pivot divot, ready to pivot it for the whole window")

    def touch(self, name: str) -> None:
        self._prompt(f"touch {name}")

    def away(self) -> None:
        pass


# ------------------------------------------------------------------------------------- steps


def pivot(client: GraphClient, hand, duration_s: float, out=None) -> PivotCalibrate.Result:
    """Pivot-calibrate the pointer; RegistrationError with the node's reason when it fails."""
    hand.pivot()
    window = f"{duration_s:g} s" if duration_s else "the node's pivot_duration_s"
    print(f"pivot calibration: pivot the pointer about the divot ({window})", file=out or sys.stdout, flush=True)
    last = [0.0]

    def on_feedback(fb) -> None:
        if time.monotonic() - last[0] >= PROGRESS_S:
            last[0] = time.monotonic()
            print(f"  {fb.frames:5d} poses, rotation spread {fb.rotation_deg:5.1f} deg", file=out or sys.stdout,
                  flush=True)

    outcome = client.send_goal(PivotCalibrate, contract.REGISTRATION_PIVOT_CALIBRATE,
                               PivotCalibrate.Goal(duration_s=float(duration_s)), timeout=duration_s + 60.0 + REPLY_S,
                               on_feedback=on_feedback)
    result = outcome.result
    if not (outcome.succeeded and result.success):
        raise RegistrationError(result.message or "pivot calibration failed")
    print(f"  {result.message}", file=out or sys.stdout, flush=True)
    return result


def touch_all(client: GraphClient, hand, names: tuple[str, ...], duration_s: float, attempts: int,
              out=None) -> list[TouchFiducial.Response]:
    """Touch every fiducial in turn (up to ``attempts`` tries each); RegistrationError with the
    node's reason for one that could not be touched."""
    touched = []
    for i, name in enumerate(names, 1):
        for attempt in range(1, attempts + 1):
            hand.touch(name)
            response = client.call(TouchFiducial, contract.REGISTRATION_TOUCH,
                                   TouchFiducial.Request(name=name, duration_s=float(duration_s)),
                                   timeout=duration_s + 60.0 + REPLY_S)
            if response.success:
                print(f"touch {i}/{len(names)}: {response.message}", file=out or sys.stdout, flush=True)
                touched.append(response)
                break
            print(f"touch {i}/{len(names)}: {response.message}"
                  + (f" (try {attempt} of {attempts})" if attempts > 1 else ""), file=out or sys.stdout, flush=True)
        else:
            raise RegistrationError(f"{name} could not be touched: {response.message}")
    return touched


def compute(client: GraphClient, fiducials: mk.FiducialSet, fle_mm: float):
    """Register the touched fiducials to their image places; the RegistrationResult, or
    RegistrationError with the node's reason."""
    request = ComputeRegistration.Request(names=list(fiducials.names),
                                          image_mm=[float(v) for v in np.ravel(fiducials.image_mm)],
                                          image_fle_mm=float(fle_mm))
    response = client.call(ComputeRegistration, contract.REGISTRATION_COMPUTE, request, timeout=30.0)
    if not response.success:
        raise RegistrationError(response.message)
    return response.result


# ------------------------------------------------------------------------------------ output


def patient_T_image_mm(result) -> np.ndarray:
    """The result's ``patient_T_image`` as a 4x4 pose in mm (the message carries metres)."""
    pose = pose_msg_to_matrix(result.patient_t_image, "patient_t_image")
    pose[:3, 3] *= 1e3
    return pose


def record(result, image_fle: float, path: pathlib.Path | None = None) -> dict:
    """The ``--json`` record of a RegistrationResult."""
    return {"fiducials_file": str(path) if path else None,
            "fre_mm": float(result.fre_mm),
            "residuals_mm": {n: float(r) for n, r in zip(result.fiducial_names, result.residuals_mm, strict=True)},
            "patient_T_image": patient_T_image_mm(result).tolist(),
            "pointer_t_tip_mm": [float(v) for v in result.pointer_t_tip_mm],
            "fle_mm": float(result.fle_mm), "image_fle_mm": float(image_fle),
            "fle_from_fre_mm": float(result.fle_from_fre_mm),
            "outlier": result.outlier or None, "message": result.message}


def table(result, image_fle: float) -> list[str]:
    """The terminal table: one line per fiducial, then FRE, FLE and the outlier test's finding
    (which names the outlier, or says the set is clean)."""
    touch_fle = math.sqrt(max(result.fle_mm ** 2 - image_fle ** 2, 0.0))
    lines = ["fiducial | residual mm", "---------+------------"]
    lines += [f"{name:8s} | {residual:10.3f}" + ("   <- outlier" if name == result.outlier else "")
              for name, residual in zip(result.fiducial_names, result.residuals_mm, strict=True)]
    lines += [f"FRE {result.fre_mm:.3f} mm over {len(result.fiducial_names)} fiducials "
              f"(the FLE it implies: {result.fle_from_fre_mm:.3f} mm)",
              f"FLE used {result.fle_mm:.3f} mm (imaging {image_fle:.3f} mm, pointer and touch {touch_fle:.3f} mm)",
              result.message]
    return lines


def simulated_hand_on_graph(client: GraphClient, wait_s: float = SIM_DISCOVERY_S) -> bool:
    """Whether /tracker_sim (and so its simulated hand) is on the graph: the node seen within
    ``wait_s`` (discovery of the graph's nodes takes a moment)."""
    try:
        client.wait_until(lambda: "tracker_sim" in client.graph()[0], wait_s, "node /tracker_sim")
    except GraphError:
        return False
    return True


def register(client: GraphClient, args: argparse.Namespace, fiducials: mk.FiducialSet, fle_mm: float,
             out=None):
    """The whole procedure on the graph; the published RegistrationResult."""
    client.wait_until(lambda: "registration" in client.graph()[0], args.server_timeout, "node /registration")
    simulated = simulated_hand_on_graph(client)
    hand = SimulatedHand(client) if simulated else PersonHand()
    print(f"register {fiducials.path}: {len(fiducials.names)} fiducials ({', '.join(fiducials.names)}), imaging FLE "
          f"{fle_mm:.3f} mm; " + ("the simulated hand holds the pointer" if simulated else "prompting on the terminal"),
          file=out or sys.stdout, flush=True)
    try:
        if not args.skip_pivot:
            pivot(client, hand, args.pivot_duration_s, out)
        touch_all(client, hand, fiducials.names, args.touch_duration_s, args.attempts, out)
    finally:
        if simulated:
            hand.away()
    return compute(client, fiducials, fle_mm)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_options(args)
        fiducials = mk.load_fiducials(args.fiducials or default_fiducials_path())
        fle_mm = image_fle_mm(fiducials, args.image_fle_mm)
    except (mk.MarkupsError, RegistrationError) as exc:
        print(f"register refused: {exc}", file=sys.stderr)
        return EXIT_FAILED
    try:
        with GraphClient("register_client") as client:
            result = register(client, args, fiducials, fle_mm)
    except (GraphError, RegistrationError) as exc:
        print(f"register: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt as exc:
        print(f"\nregister: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    print()
    print("\n".join(table(result, fle_mm)))
    if args.json is not None:
        args.json.write_text(json.dumps(record(result, fle_mm, fiducials.path), indent=2))
        print(f"result: {args.json}")
    return EXIT_OUTLIER if result.outlier else EXIT_CLEAN


if __name__ == "__main__":
    sys.exit(main())
