"""Shared fixtures: small real tasks and programs, built once per session.

MuJoCo picks its OpenGL backend at import, so the test process chooses EGL (Mesa) before any
test imports mujoco, unless MUJOCO_GL is set already; OSMesa is tested in child processes.
"""

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from vjsim.pipeline import optimize_task
from vjsim.task import builtin_task_path, load_task


@pytest.fixture(scope="session")
def small_task():
    """The paper task on a 4 × 4 grid at 120 mm pitch (some points admissible, some not)."""
    task = load_task(builtin_task_path("paper_box"))
    return dataclasses.replace(task, name="small-box", count=(4, 4), pitch=(0.12, 0.12))


@pytest.fixture(scope="session")
def small_program(small_task):
    return optimize_task(small_task).program
