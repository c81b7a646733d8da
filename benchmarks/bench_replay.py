"""MuJoCo replay of the full 25 × 25 unload at 1 mm steps (goal: ≤ 10 s on a 2-core machine).

Run: ``python benchmarks/bench_replay.py``. Prints, per shipped example task, the replayed steps,
wall time and steps per second, and, in the same run, the cost of MuJoCo's kinematics plus
collision detection alone for one step of the same cell, with and without the tube visuals
(the validation cell leaves them out).
"""

from __future__ import annotations

import time

import mujoco

from vjsim.pipeline import optimize_task
from vjsim.replay import replay_program
from vjsim.scene import build_cell
from vjsim.task import builtin_task_path, load_task


def mujoco_step_cost(task, visuals: bool, n: int = 3000) -> float:
    cell = build_cell(task, visuals=visuals)
    data = mujoco.MjData(cell.model)
    data.qpos[cell.qpos_adr] = cell.robot.home
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_kinematics(cell.model, data)
        mujoco.mj_collision(cell.model, data)
    return (time.perf_counter() - start) / n


def main() -> None:
    for name in ("paper_box", "kr6_box"):
        task = load_task(builtin_task_path(name))
        program = optimize_task(task).program
        start = time.perf_counter()
        replay = replay_program(program)
        seconds = time.perf_counter() - start
        print(f"{name}: {len(program.points)} points ({program.admissible} admissible), {replay.steps} steps in {seconds:.2f} s "
              f"-> {replay.steps / seconds:,.0f} steps/s, {sum(p.passed for p in replay.points)} passed")  # fmt: skip
        lean, full = mujoco_step_cost(task, False), mujoco_step_cost(task, True)
        print(f"  mj_kinematics + mj_collision per step: {lean * 1e6:.1f} us without tube visuals, {full * 1e6:.1f} us with "
              f"(ratio {full / lean:.2f}); Python and checks: {seconds / replay.steps * 1e6 - lean * 1e6:.1f} us/step")  # fmt: skip


if __name__ == "__main__":
    main()
