"""Command-line interface: argparse sub-commands, and the mapping of errors to exit codes.

Exit codes: 0 done and every check passed · 1 done, but some check failed · 2 bad input or usage
(one line naming the file and key) · 3 the environment cannot do it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from . import __version__
from .errors import EXIT_CHECK_FAILED, EXIT_OK, VjsimError

ROUND_TRIP_TOLERANCE = 1e-9  # m and rad


def _cmd_robots(args: argparse.Namespace) -> int:
    from .robots import load_robot, robot_names, round_trip_error

    names = args.names or robot_names()
    robots = [load_robot(name) for name in names]
    failed = 0
    for robot in robots:
        p = robot.opw
        print(f"{robot.name}: {robot.title}")
        lengths = ", ".join(f"{k}={1e3 * getattr(p, k):g}" for k in ("a1", "a2", "b", "c1", "c2", "c3", "c4"))
        print(f"  OPW [mm]: {lengths}")
        print(f"  offsets [deg]: {np.degrees(p.offsets).round(3).tolist()}  signs: {list(p.signs)}")
        limits = ", ".join(f"A{j + 1} {lo:+g}/{hi:+g}" for j, (lo, hi) in enumerate(zip(np.degrees(robot.lower), np.degrees(robot.upper))))
        print(f"  limits [deg]: {limits}")
        print(f"  max speed [deg/s]: {np.degrees(robot.max_speed).round(1).tolist()}")
        print(f"  source: {robot.source}")
        dp, dr, found = round_trip_error(robot, samples=args.samples)
        ok = dp < ROUND_TRIP_TOLERANCE and dr < ROUND_TRIP_TOLERANCE and found
        failed += not ok
        verdict = "ok" if ok else "FAILED"
        print(f"  FK/IK round trip ({args.samples} poses, all 8 slots): {verdict}  max error {dp:.1e} m, {dr:.1e} rad")
    print(f"{len(robots) - failed} of {len(robots)} robots passed the self-check")
    return EXIT_OK if failed == 0 else EXIT_CHECK_FAILED


def _cmd_optimize(args: argparse.Namespace) -> int:
    from .files import prepare_output_dir
    from .pipeline import run_optimize
    from .task import load_task

    task = load_task(args.task)
    out_dir = prepare_output_dir(args.out)
    outcome = run_optimize(task, out_dir, plots=not args.no_plots)
    program = outcome.program
    n = len(program.points)
    config = "auto" if task.config is None else task.config
    print(f"{task.name}: {task.robot}, {task.count[0]} x {task.count[1]} = {n} points, lift {task.lift_height * 1e3:g} mm in {task.lift_steps} steps, config {config}")
    print(f"  admissible before (taught alpha {np.degrees(task.lift_alpha):g} deg): {program.admissible_before} of {n}")
    print(f"  admissible after optimisation:            {program.admissible} of {n}")
    margins = [p.margin for p in program.points if p.admissible]
    if margins:
        print(f"  joint-limit margin of admissible lifts: min {np.degrees(min(margins)):.2f} deg, mean {np.degrees(np.mean(margins)):.2f} deg")
    print(f"  optimiser: {outcome.seconds:.2f} s")
    for path in outcome.files:
        print(f"  wrote {path}")
    if args.strict and program.admissible < n:
        print(f"  --strict: {n - program.admissible} points are not admissible")
        return EXIT_CHECK_FAILED
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    parser = argparse.ArgumentParser(prog="vjsim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vjsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    robots = sub.add_parser("robots", help="list the built-in robots and self-check their kinematics")
    robots.add_argument("names", nargs="*", help="robots to show (default: all)")
    robots.add_argument("--samples", type=int, default=1000, help="random poses per robot (default 1000)")
    robots.set_defaults(run=_cmd_robots)

    optimize = sub.add_parser("optimize", help="choose alpha0/alpha1 per grid point; write program.json and plots")
    optimize.add_argument("task", help="task file (TOML)")
    optimize.add_argument("--out", required=True, help="output folder")
    optimize.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    optimize.add_argument("--strict", action="store_true", help="exit 1 unless every point is admissible")
    optimize.set_defaults(run=_cmd_optimize)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``vjsim`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except VjsimError as error:
        print(f"vjsim {args.command}: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"vjsim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
