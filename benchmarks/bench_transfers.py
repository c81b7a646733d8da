"""Planning the transfers: its cost per PTP, the share that needs via points, their cycle-time cost.

Run: ``python benchmarks/bench_transfers.py``. For each shipped task (the re-rack one included) and the paper box behind a
low wall (tests/test_transfers.py's, on the same box at 5 × 5: most of its transfers need via points), in one run: the PTPs proven, how
many direct, with taught via points and with OMPL's, the planning time (ms per PTP), the cycle time
of the planned program against the same program without its via points (what the direct PTPs
would take, although they fail), and the replay of the planned program — the proof's time against
the unplanned program's proof in the same run (the baseline), and the points that fail (0: the
gap between what the program admits and what the proof passes). Planning uses the replay's
worker processes (one per core); the proofs run on one.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from machine import Steal

from vjsim.app.pipeline import optimize_task
from vjsim.cell.replay import replay_program
from vjsim.cell.transfers import plan_transfers
from vjsim.model.robots import load_robot
from vjsim.model.task import builtin_task_path, load_task, parse_task_text
from vjsim.plan.program import NO_VIA

LOW_WALL = "\n[[scene.obstacle]]\nxyz = [450.0, 330.0, -150.0]\nsize = [400.0, 20.0, 120.0]\n"


def _tasks():
    for name in ("paper_box", "kr6_box", "kr6_rerack"):
        yield name, load_task(builtin_task_path(name))
    text = Path(builtin_task_path("paper_box")).read_text(encoding="utf-8").replace("count = [25, 25]", "count = [5, 5]").replace("pitch = [20.0, 20.0]", "pitch = [120.0, 120.0]")
    yield "paper_box on 5 x 5 behind a low wall", parse_task_text(text + LOW_WALL, "walled.toml")


def main() -> None:
    for name, task in _tasks():
        robot = load_robot(task.robot)
        program = optimize_task(task, robot).program
        with Steal() as steal:
            start = time.perf_counter()
            planned, stats = plan_transfers(program, robot)
            seconds = time.perf_counter() - start
        direct = dataclasses.replace(planned, points=[dataclasses.replace(p, via_approach=NO_VIA, via_place=NO_VIA) for p in planned.points], via_retreat=NO_VIA)
        t0 = time.perf_counter()
        proof = replay_program(planned, robot, workers=1)
        t_planned = time.perf_counter() - t0
        t0 = time.perf_counter()
        unplanned = replay_program(program, robot, workers=1)
        t_unplanned = time.perf_counter() - t0
        cycle = sum(p.cycle_time for p in proof.points)
        cycle_direct = sum(p.cycle_time for p in replay_program(direct, robot, workers=1).points)
        failed = sum(any(f.check != "not_admissible" for f in p.failures) for p in proof.points)
        failed_before = sum(any(f.check != "not_admissible" for f in p.failures) for p in unplanned.points)
        print(
            f"{name}: {program.admissible} admissible, {planned.admissible} after planning; {stats.transfers} PTPs in {seconds:.1f} s "
            f"({1e3 * seconds / max(stats.transfers, 1):.1f} ms each){steal.note}: {stats.direct} direct, {stats.taught} taught via points, "
            f"{stats.sampled} OMPL, {stats.failed} no path ({100 * (stats.taught + stats.sampled) / max(stats.transfers, 1):.1f} % need via points; {stats.vias} via points)"
        )
        print(f"  cycle time {cycle:.1f} s, {cycle - cycle_direct:+.1f} s for the via points ({100 * (cycle / cycle_direct - 1):+.2f} %)")
        print(f"  proof: {failed} points fail (unplanned: {failed_before}); {t_planned:.1f} s on 1 process, {t_planned / t_unplanned:.2f}x the unplanned program's {t_unplanned:.1f} s")


if __name__ == "__main__":
    main()
