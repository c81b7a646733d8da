"""IK throughput of vjsim (all 8 solutions) against py-opw-kinematics (Rust) on the same poses.

Run: ``python benchmarks/bench_kinematics.py [--poses 100000]`` (needs the ``bench`` extra).
Prints solutions per second of each, their ratio, and the peak memory of an IK over 1,000,000
poses (measured in a child process, so the figures of the two parts do not mix).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time

import numpy as np

import vjsim


def _best_of(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _reference_robot(robot):
    from py_opw_kinematics import KinematicModel, Robot

    p = robot.opw
    model = KinematicModel(
        a1=p.a1 * 1e3, a2=p.a2 * 1e3, b=p.b * 1e3, c1=p.c1 * 1e3, c2=p.c2 * 1e3, c3=p.c3 * 1e3, c4=p.c4 * 1e3,
        offsets=tuple(np.degrees(p.offsets)), flip_axes=tuple(s < 0 for s in p.signs),
    )  # fmt: skip
    return Robot(model, degrees=False)


def compare(n: int, repeats: int) -> None:
    from scipy.spatial.transform import RigidTransform

    robot = vjsim.load_robot("kr6r700sixx")
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, size=(n, 6))
    T = robot.fk(q)
    t_vjsim = _best_of(lambda: robot.ik(T), repeats)
    solutions = np.isfinite(robot.ik(T)).all(axis=-1).sum()
    print(f"vjsim Robot.ik: {n} poses in {t_vjsim * 1e3:.1f} ms -> {n / t_vjsim:,.0f} poses/s, "
          f"{solutions / t_vjsim:,.0f} solutions/s ({solutions / n:.2f} per pose)")  # fmt: skip
    try:
        reference = _reference_robot(robot)
    except ImportError:
        print("py-opw-kinematics not installed (pip install -e .[bench]); no ratio")
        return
    T_mm = T.copy()
    T_mm[:, :3, 3] *= 1e3
    poses = RigidTransform.from_matrix(T_mm)
    t_ref = _best_of(lambda: reference.batch_inverse(poses), repeats)
    print(f"py-opw-kinematics batch_inverse: {n} poses in {t_ref * 1e3:.1f} ms -> {n / t_ref:,.0f} solutions/s (1 per pose)")
    print(f"ratio (vjsim solutions/s over py-opw-kinematics solutions/s): {(solutions / t_vjsim) / (n / t_ref):.1f}x; "
          f"poses/s ratio: {t_ref / t_vjsim:.2f}x")  # fmt: skip


def memory(n: int) -> None:
    robot = vjsim.load_robot("kr6r700sixx")
    q = np.random.default_rng(1).uniform(robot.lower, robot.upper, size=(n, 6))
    T = robot.fk(q)
    del q
    Q = robot.ik(T)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"IK of {n:,} poses: result {Q.nbytes / 2**20:.0f} MiB, input {T.nbytes / 2**20:.0f} MiB, "
          f"peak resident {peak:.0f} MiB")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--memory-poses", type=int, default=1_000_000)
    parser.add_argument("--memory-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_only:
        memory(args.memory_poses)
        return
    compare(args.poses, args.repeats)
    subprocess.run([sys.executable, __file__, "--memory-only", "--memory-poses", str(args.memory_poses)], check=True)


if __name__ == "__main__":
    main()
