"""The optimise stage as a function: task → program.json (+ plots), with timings for the summary."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .lift import LiftGeometry
from .optimize import GridSolution, OptimizerOptions, optimize_grid, taught_program
from .program import Program, build_program, write_program
from .robots import load_robot
from .task import Task

PLOT_FILES = ("workspace_map.png", "reachability_before.png", "reachability_after.png", "orientation_field.png")


@dataclass
class OptimizeOutcome:
    """What the optimise stage produced: the program, the taught evaluation, the optimiser's
    wall time [s] and the files written."""

    program: Program
    before: GridSolution
    seconds: float
    files: list[Path] = field(default_factory=list)


def optimize_task(task: Task, options: OptimizerOptions | None = None) -> OptimizeOutcome:
    """Optimise a task in memory (nothing written)."""
    robot = load_robot(task.robot)
    geometry = LiftGeometry.from_task(task)
    start = time.perf_counter()
    before = taught_program(robot, geometry, task.config, task.lift_alpha)
    solution = optimize_grid(robot, geometry, task.config, task.lift_alpha, options)
    seconds = time.perf_counter() - start
    return OptimizeOutcome(build_program(task, geometry, solution, before), before, seconds)


def run_optimize(task: Task, out_dir: Path, plots: bool = True) -> OptimizeOutcome:
    """Optimise and write ``out_dir/program.json`` and, unless ``plots`` is False, the four PNGs."""
    outcome = optimize_task(task)
    program = outcome.program
    path = out_dir / "program.json"
    write_program(program, path)
    outcome.files.append(path)
    if plots:
        from . import plots as figures

        robot = load_robot(task.robot)
        before = outcome.before.result
        after_slack = np.array([p.slack for p in program.points])
        after_ok = np.array([p.admissible for p in program.points])
        figures.plot_workspace_map(robot, task, out_dir / PLOT_FILES[0])
        figures.plot_reachability(task, before.slack, before.admissible, out_dir / PLOT_FILES[1], f"taught α = {np.degrees(task.lift_alpha):g}°")
        figures.plot_reachability(task, after_slack, after_ok, out_dir / PLOT_FILES[2], "optimised α0, α1")
        figures.plot_orientation_field(program, out_dir / PLOT_FILES[3])
        outcome.files += [out_dir / name for name in PLOT_FILES]
    return outcome
