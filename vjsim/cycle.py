"""The unload cycle as motions: PTP and LIN trajectories for every grid point of a program.

Per admissible grid point: PTP **approach** to the lift top (from the previous point's last pose,
the first from the robot's home) and LIN down to the tube; grip; LIN **lift** with α interpolated
linearly from α0 to α1 as the controller does; PTP to the drop-off (**place**) when the task has
one; release. After the last point a PTP **retreat** returns home. LIN motions are interpolated
every ``step`` metres and :data:`ANGLE_STEP` of tool rotation (and at the optimiser's samples) and
solved with the robot's own IK in the program's configuration, continuing the program's 2π
branch; PTP motions are interpolated in joint space, every :data:`ANGLE_STEP` of the leading joint,
and timed as a synchronous PTP at full speed. LIN timing: :meth:`LiftGeometry.durations`.

The replay checks these motions in MuJoCo; the renderer films them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import unwrap
from .lift import LiftGeometry
from .program import ProgramPoint
from .robots import load_robot
from .task import Task

ANGLE_STEP = np.radians(0.5)  # interpolation step of rotations [rad]


@dataclass
class Trajectory:
    """One motion: joint values ``q`` ``(n, 6)`` [rad], commanded TCP poses ``(n, 4, 4)``, step
    durations ``dt`` ``(n − 1,)`` [s], whether the tube is held, and the slot for LIN motions."""

    motion: str
    kind: str  # "PTP" or "LIN"
    q: np.ndarray
    T_tcp: np.ndarray
    dt: np.ndarray
    holding: bool
    config: int | None = None
    v: np.ndarray | None = None  # virtual joint of LIN steps [m]


@dataclass
class PointCycle:
    """The motions of one grid point in order; ``lift`` and ``samples`` (the indices of the
    optimiser's samples in it) for the consistency checks; ``place_out_of_reach`` [m], 0 when the
    drop-off is reachable or absent (then there is no place motion)."""

    motions: list[Trajectory]
    lift: Trajectory
    samples: np.ndarray
    place_out_of_reach: float = 0.0


class CyclePlanner:
    """Builds the trajectories of a task's unload cycle; ``step`` is the LIN step [m]."""

    def __init__(self, task: Task, step: float):
        self.task = task
        self.robot = load_robot(task.robot)
        self.step = step
        self.geometry = LiftGeometry.from_task(task)
        self.T_flange_tcp = task.T_flange_tcp

    def ptp(self, motion: str, q_from: np.ndarray, q_to: np.ndarray, holding: bool) -> Trajectory:
        delta = q_to - q_from
        n = max(int(np.ceil(np.abs(delta).max() / ANGLE_STEP)), 1)
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        q = q_from + s * delta
        duration = np.max(np.abs(delta) / self.robot.max_speed)
        T = self.robot.fk(q) @ self.T_flange_tcp
        return Trajectory(motion, "PTP", q, T, np.full(n, duration / n), holding)

    def lift_path(self, index: int, point: ProgramPoint) -> tuple[Trajectory, np.ndarray]:
        """The LIN lift of a point and its λ values (0 to 1, dense, including the optimiser's samples)."""
        a0, a1 = point.alpha
        n = max(int(np.ceil(self.task.lift_height / self.step)), int(np.ceil(abs(a1 - a0) / ANGLE_STEP)), 1)
        lam = np.union1d(np.linspace(0.0, 1.0, n + 1), self.geometry.lam)
        alpha = a0 + lam * (a1 - a0)
        T_tcp = self.geometry.tcp_poses(np.array(index), alpha, lam)
        q, v = self.robot.ik_virtual(T_tcp @ self.geometry.T_tcp_flange, point.config)
        q = unwrap(np.concatenate([point.q[:1], q]), axis=0)[1:]  # continue from the program's branch
        dt = self.geometry.durations(alpha, lam)
        return Trajectory("lift", "LIN", q, T_tcp, dt, True, point.config, v), lam

    def plan_point(self, index: int, point: ProgramPoint, q_prev: np.ndarray) -> PointCycle:
        """Approach, down, lift and (when the task has a drop-off) place of one admissible point."""
        lift, lam = self.lift_path(index, point)
        down = Trajectory("approach", "LIN", lift.q[::-1], lift.T_tcp[::-1], lift.dt[::-1], False, point.config, lift.v[::-1])
        motions = [self.ptp("approach", q_prev, point.q[-1], holding=False), down, lift]
        cycle = PointCycle(motions, lift, np.searchsorted(lam, self.geometry.lam))
        if self.task.T_base_place is not None:
            q_place, v = self.robot.solve_near(self.task.T_base_place @ self.geometry.T_tcp_flange, point.config, lift.q[-1])
            if v == 0.0:
                motions.append(self.ptp("place", lift.q[-1], q_place, holding=True))
            else:
                cycle.place_out_of_reach = abs(v)
        return cycle
