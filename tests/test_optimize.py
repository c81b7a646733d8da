"""The optimiser against dense brute force, α0 ≠ α1 where a long lift needs it, margins, auto config."""

import dataclasses

import numpy as np
import pytest

import vjsim
from vjsim.app.pipeline import optimize_task
from vjsim.model.robots import load_robot
from vjsim.model.task import builtin_task_path, load_task, parse_task_text
from vjsim.plan.lift import LiftGeometry
from vjsim.plan.optimize import OptimizerOptions, evaluate, optimize_grid, taught_program
from vjsim.plan.program import program_to_dict

STEP = np.radians(3.0)


def _brute_force(robot, geometry, point, config):
    """Best exact lift over a dense (α0, α1) grid: (any admissible, best margin among admissible)."""
    a = np.arange(-np.pi, np.pi, STEP)
    A0, A1 = (m.ravel() for m in np.meshgrid(a, a, indexing="ij"))
    result = evaluate(robot, geometry, np.full(len(A0), point), A0, A1, config)
    margin = np.where(result.admissible, result.margin, -np.inf)
    return result.admissible.any(), margin.max()


def _small(name, count, pitch, height, **replace):
    text = load_task(builtin_task_path(name))
    task = dataclasses.replace(text, count=count, pitch=pitch, lift_height=height, **replace)
    return task, vjsim.load_robot(task.robot), LiftGeometry.from_task(task)


@pytest.mark.parametrize(
    "name,count,pitch,height",
    [("paper_box", (3, 3), (0.24, 0.24), 0.1), ("paper_box", (2, 3), (0.3, 0.2), 0.5), ("kr6_box", (3, 3), (0.24, 0.24), 0.3)],
)
def test_finds_every_point_that_brute_force_finds(name, count, pitch, height):
    task, robot, geometry = _small(name, count, pitch, height)
    solution = optimize_grid(robot, geometry, task.config, task.lift_alpha)
    found_any = False
    for point in range(task.n_points):
        admissible, margin = _brute_force(robot, geometry, point, task.config)
        found_any |= admissible
        if admissible:
            assert solution.result.admissible[point], point
            # as good as the dense grid, give or take the pattern search's final step (0.1°) times the slope
            assert solution.result.margin[point] >= margin - np.radians(0.25), point
    assert found_any and not solution.result.admissible.all() or task.n_points == solution.result.admissible.sum()


def _pinned_wrist_robot():
    """paper6r with A6 pinned to ±5° and the other joints free: the tool may hardly turn."""
    base = vjsim.load_robot("paper6r")
    return dataclasses.replace(base, lower=np.r_[np.full(5, -np.pi), np.radians(-5.0)], upper=np.r_[np.full(5, np.pi), np.radians(5.0)])


def test_long_sideways_lift_needs_alpha0_neq_alpha1():
    """A lift along the base y axis sweeps θ1; with A6 pinned the tool must turn during the lift."""
    text = """robot = "paper6r"
[tool]
xyz = [150.0, 0.0, 100.0]
[box]
xyz = [250.0, -150.0, 0.0]
abc = [0.0, 0.0, 90.0]
count = [3, 3]
pitch = [50.0, 50.0]
[lift]
height = 200.0
"""
    task = parse_task_text(text, "sideways.toml")
    robot = _pinned_wrist_robot()
    geometry = LiftGeometry.from_task(task)
    solution = optimize_grid(robot, geometry, 0, 0.0)
    a = np.radians(np.arange(-180.0, 180.0, 1.0))
    constant = evaluate(robot, geometry, np.repeat(np.arange(9), len(a)), np.tile(a, 9), np.tile(a, 9), 0)
    assert not constant.admissible.any()  # no constant α works at any point
    assert solution.result.admissible.sum() >= 3
    ok = solution.result.admissible
    assert np.all(np.abs(solution.alpha1[ok] - solution.alpha0[ok]) > np.radians(5.0))
    for point in range(9):
        admissible, _ = _brute_force(robot, geometry, point, 0)
        assert solution.result.admissible[point] or not admissible


def test_paper_task_improves_and_beats_coarse_sampling():
    task = load_task(builtin_task_path("paper_box"))
    robot = vjsim.load_robot(task.robot)
    geometry = LiftGeometry.from_task(task)
    before = taught_program(robot, geometry, task.config, task.lift_alpha)
    solution = optimize_grid(robot, geometry, task.config, task.lift_alpha)
    assert before.result.admissible.sum() == 170
    assert solution.result.admissible.sum() == 559
    # RoboDK-style: constant α in 20° steps
    a = np.radians(np.arange(-180.0, 180.0, 20.0))
    P = task.n_points
    coarse = evaluate(robot, geometry, np.repeat(np.arange(P), len(a)), np.tile(a, P), np.tile(a, P), 0)
    coarse_margin = np.where(coarse.admissible, coarse.margin, -np.inf).reshape(P, len(a)).max(axis=1)
    coarse_ok = np.isfinite(coarse_margin)
    assert np.all(solution.result.admissible[coarse_ok])
    assert np.all(solution.result.margin[coarse_ok] >= coarse_margin[coarse_ok] - 1e-12)
    assert solution.result.admissible.sum() >= coarse_ok.sum()
    assert solution.result.margin[coarse_ok].mean() > coarse_margin[coarse_ok].mean() + np.radians(1.0)
    # inadmissible points keep the best compromise and record it
    bad = ~solution.result.admissible
    assert np.all((solution.result.slack[bad] > 0) | (solution.result.violation[bad] > 0) | (solution.result.jump[bad] > np.radians(45)))


def test_auto_config_is_at_least_as_good_as_each_slot():
    task, robot, geometry = _small("kr6_box", (2, 3), (0.25, 0.2), 0.2)
    auto = optimize_grid(robot, geometry, None, 0.0)
    for slot in (0, 1, 4):
        single = optimize_grid(robot, geometry, slot, 0.0)
        assert auto.result.admissible.sum() >= single.result.admissible.sum()
    assert set(np.unique(auto.config)) <= set(range(8))
    assert np.all(robot.configuration(auto.result.q[auto.result.admissible][:, 0]) == auto.config[auto.result.admissible])


def test_program_is_deterministic_and_consistent():
    task, robot, geometry = _small("paper_box", (4, 4), (0.12, 0.12), 0.1)
    a = program_to_dict(optimize_task(task, load_robot(task.robot)).program)
    b = program_to_dict(optimize_task(task, load_robot(task.robot)).program)
    assert a == b
    for point in optimize_task(task, load_robot(task.robot)).program.points:
        # the commanded joints reproduce the TCP poses, are continuous and in the limits
        T = robot.fk(point.q) @ task.T_flange_tcp
        if point.admissible:
            assert np.abs(T - point.poses).max() < 1e-9
            assert np.all(point.q >= robot.lower) and np.all(point.q <= robot.upper)
            assert np.abs(np.diff(point.q, axis=0)).max() < np.radians(45)
            assert np.all(robot.configuration(point.q) == point.config)
            assert point.margin >= 0 and point.slack == 0 and point.limit_violation == 0


def test_result_does_not_depend_on_the_thread_split():
    task, robot, geometry = _small("kr6_box", (8, 9), (0.06, 0.05), 0.1)
    one = optimize_grid(robot, geometry, task.config, 0.0, OptimizerOptions(workers=1))
    two = optimize_grid(robot, geometry, task.config, 0.0, OptimizerOptions(workers=2))
    for a, b in ((one.alpha0, two.alpha0), (one.alpha1, two.alpha1), (one.result.q, two.result.q), (one.result.margin, two.result.margin)):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("name", ["irb2400", "lrmate200ic", "kr6r700sixx", "paper6r"])
def test_a_task_without_config_is_optimised_in_the_taught_one(name):
    """No config in the task file: of slot 0 and slot 4 (the same arm, the wrist turned over) the
    one whose lifts keep |A4| under 90° at more points, over the shipped KR 6 box's kind of box (for
    the IRB 2400 where its axes reach it: 900 mm out, 500 mm up). Slot 4 turns A4 to ±180° at every
    point; every robot keeps slot 0, unturned. (Before the IRB 2400's axis-3 range bounded its
    controller's axis, its slot 0 seemed to reach the low box with A4 turned at 584 of 625 points.)"""
    import dataclasses
    import re

    from vjsim.app.pipeline import turned_wrists
    from vjsim.model.task import TAUGHT, builtin_task_path

    text = re.sub(r"(?m)^config = .*$", "", builtin_task_path("kr6_box").read_text().replace('robot = "kr6r700sixx"', f'robot = "{name}"'))
    if name == "irb2400":  # (on the floor 300 mm out, its forearm would have to point down past axis 3's -60 deg)
        text = text.replace("xyz = [300.0, -240.0, 0.0]", "xyz = [900.0, -240.0, 500.0]")
    task = parse_task_text(re.sub(r"(?m)^\[box\.search\]\n(?:(?!\[).*\n)*", "", text), "taught.toml")
    robot = load_robot(name)
    assert task.config == TAUGHT and task.to_dict()["config"] == "taught"
    taught = optimize_task(task, robot).program
    slots = {slot: optimize_task(dataclasses.replace(task, config=slot), robot).program for slot in (0, 4)}
    assert taught.task.config in (0, 4) and turned_wrists(taught) == min(turned_wrists(p) for p in slots.values()) == 0
    assert taught.task.config == 0 and taught.admissible > 0
    if name == "irb2400":
        assert turned_wrists(slots[4]) == slots[4].admissible == taught.admissible
