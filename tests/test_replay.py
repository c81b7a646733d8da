"""The MuJoCo replay: a clean program passes; injected faults are caught at the right point and motion."""

import dataclasses

import mujoco
import numpy as np
import pytest

from cells import kr6_cell
from vjsim.pipeline import optimize_task
from vjsim.replay import replay_program
from vjsim.scene import build_cell
from vjsim.task import parse_task_text

CELL = kr6_cell("cell", (3, 3), place=True)


@pytest.fixture(scope="module")
def clean():
    task = parse_task_text(CELL, "cell.toml")
    program = optimize_task(task).program
    assert program.admissible == 9
    return program


def _failures(replay):
    return {(p.index, f.check, f.motion) for p in replay.points for f in p.failures}


def _tampered(program, index, **changes):
    points = list(program.points)
    points[index] = dataclasses.replace(points[index], **changes)
    return dataclasses.replace(program, points=points)


def test_clean_program_passes(clean):
    replay = replay_program(clean)
    assert replay.passed, _failures(replay)
    # approach (PTP + LIN down), lift and place, every 1 mm of the 100 mm lift at least
    assert all(p.steps > 2 * 100 for p in replay.points)
    assert replay.steps == sum(p.steps for p in replay.points)


def test_joint_pushed_past_a_limit(clean):
    q = clean.points[4].q.copy()
    q[-1, 1] = 0.05 + np.radians(45.0)  # A2 beyond +45° at the lift top
    replay = replay_program(_tampered(clean, 4, q=q))
    failures = _failures(replay)
    assert ((1, 1), "joint_limit", "approach") in failures  # the PTP goes to the tampered top
    assert ((1, 1), "discontinuity", "lift") in failures  # and the program no longer matches its lift
    assert all(index == (1, 1) or check == "discontinuity" for index, check, _ in failures)
    detail = next(f.detail for f in replay.points[4].failures if f.check == "joint_limit")
    assert "A2" in detail


def test_obstacle_across_one_lift(clean):
    text = CELL + """[scene]
[[scene.obstacle]]
xyz = [360.0, 0.0, 50.0]
size = [20.0, 20.0, 20.0]
"""
    task = parse_task_text(text, "obstacle.toml")
    replay = replay_program(dataclasses.replace(clean, task=task))
    bad = {p.index for p in replay.points if not p.passed}
    assert (1, 1) in bad and len(bad) <= 3  # the 120 mm tool arm may also reach it from a neighbour
    fingers = {f.motion for f in replay.points[4].failures if "obstacle_0 hits tool_finger" in f.detail}
    assert fingers == {"approach", "lift"}  # the fingers pass right through it over (1, 1)
    assert all(f.check == "collision" and "obstacle_0" in f.detail for p in replay.points for f in p.failures)


def test_tube_moved_into_the_gripper_path(clean):
    cell = build_cell(clean.task, visuals=False)
    moved = mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_GEOM, "tube_0_1")
    cell.model.geom_pos[moved, :2] = [0.004, 0.004]  # beside tube (0, 0), in the box frame
    replay = replay_program(clean, cell=cell)
    first = replay.points[0]
    assert not first.passed
    assert any(f.check == "collision" and "tube_0_1" in f.detail for f in first.failures)


def test_corrupted_pose_in_the_program(clean):
    poses = clean.points[2].poses.copy()
    poses[5, 1, 3] += 1e-3
    replay = replay_program(_tampered(clean, 2, poses=poses))
    failure = next(f for f in replay.points[2].failures)
    assert (failure.check, failure.motion) == ("tcp_error", "lift")
    assert "sample 5" in failure.detail and "1.000 mm" in failure.detail
    assert all(p.passed for i, p in enumerate(replay.points) if i != 2)


def test_model_that_disagrees_with_the_kinematics(clean):
    cell = build_cell(clean.task, visuals=False)
    link = mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_BODY, "link_3")
    cell.model.body_pos[link, 2] += 1e-4  # 0.1 mm longer upper arm
    replay = replay_program(clean, cell=cell)
    assert not replay.passed
    first = replay.points[0].failures[0]
    assert first.check == "tcp_error" and first.motion == "approach" and first.step == 0


def test_wrist_flip_near_singularity_is_too_fast():
    """A lift that passes 0.05° from the wrist singularity: A4 and A6 swing faster than the KR 6
    can turn them. The optimiser rejects it (its sample speeds are too high already); taken as
    a naive program would, the replay catches the flip at every millimetre."""
    text = """robot = "kr6r700sixx"
[tool]
xyz = [0.0, 0.0, 100.0]
[box]
xyz = [375.0, 0.0, -195.0]
abc = [0.0, 0.0, 0.05]
count = [1, 1]
pitch = [20.0, 20.0]
[lift]
height = 100.0
"""
    program = optimize_task(parse_task_text(text, "flip.toml")).program
    assert not program.points[0].admissible
    replay = replay_program(_tampered(program, 0, admissible=True))
    speed = [f for f in replay.points[0].failures if f.check == "joint_speed"]
    assert {f.motion for f in speed} == {"approach", "lift"}
    assert all(f.detail.startswith(("A4", "A6")) for f in speed)


def test_not_admissible_points_fail_without_replay(clean):
    replay = replay_program(_tampered(clean, 7, admissible=False))
    point = replay.points[7]
    assert [f.check for f in point.failures] == ["not_admissible"] and point.steps == 0
    assert sum(not p.passed for p in replay.points) == 1
