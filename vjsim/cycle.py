"""The unload cycle as motions: PTP, LIN and gripper trajectories for every grid point of a program.

Per admissible grid point: PTP **approach** to the lift top (from the previous point's last pose,
the first from the robot's home) with the fingers open, LIN **descend** to the tube, **grip**
(the fingers close on it), LIN **lift** with α interpolated linearly from α0 to α1 as the
controller does, PTP to the drop-off (**place**) when the task has one, and **release** (the
fingers open). After the last point a PTP **retreat** returns home.

Sampling: every motion carries its parameter s (0 to 1) and can be resampled, so that the replay
can refine it until no point of the robot, the gripper or the held tube moves more than the step
between two samples (measured in MuJoCo, :meth:`vjsim.replay.Replayer.check`). The first
sampling: LIN motions by their height plus their α turn times joint 6's reach, plus the
optimiser's samples, solved with the robot's own IK in the program's configuration, continuing the program's
2π branch; PTP motions on a straight line in joint space, by Σ_j |Δq_j|·reach_j (reach_j: the farthest
point that joint j carries from its axis, from the cell: a bound on any point's travel), timed as a synchronous PTP
at full speed; the fingers by their opening. LIN timing: :meth:`LiftGeometry.durations`.

The replay checks these motions in MuJoCo; the renderer films them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .geometry import unwrap
from .lift import LiftGeometry
from .program import ProgramPoint
from .robots import Robot
from .task import Task

GRIP_TIME = 0.3  # [s] the fingers' closing or opening time (the KRL export waits as long)


@dataclass
class Trajectory:
    """One motion: joint values ``q`` ``(n, 6)`` [rad], commanded TCP poses ``(n, 4, 4)``, step
    durations ``dt`` ``(n − 1,)`` [s], whether the tube is held, the fingers' opening beyond the
    closed position ``opening`` ``(n,)`` [m], the slot for LIN motions, the virtual joint of LIN
    steps ``v`` ``(n,)`` [m], and ``seat`` ``(n,)`` [m]: how far the held tube has risen from the
    place it stood (None when it has left the box)."""

    motion: str
    kind: str  # "PTP", "LIN" or "GRIPPER"
    q: np.ndarray
    T_tcp: np.ndarray
    dt: np.ndarray
    holding: bool
    opening: np.ndarray
    config: int | None = None
    v: np.ndarray | None = None
    seat: np.ndarray | None = None
    s: np.ndarray | None = None
    resample: Callable[[np.ndarray], Trajectory] | None = None

    def refined(self, parts: np.ndarray) -> Trajectory:
        """The motion with interval i split into ``parts[i]`` ``(n − 1,)`` equal parameter steps."""
        extra = [self.s[i] + (self.s[i + 1] - self.s[i]) * np.arange(1, k) / k for i, k in enumerate(parts) if k > 1]
        return self.resample(np.union1d(self.s, np.concatenate(extra))) if extra else self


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
    """Builds the trajectories of a task's unload cycle.

    ``robot`` the task's robot, ``step`` the largest displacement of any body point between two
    samples [m], ``reach`` ``(6,)`` [m] each joint's reach (:attr:`vjsim.scene.CellModel.reach`).
    """

    def __init__(self, task: Task, robot: Robot, geometry: LiftGeometry, step: float, reach: np.ndarray):
        self.task = task
        self.robot = robot
        self.step = step
        self.reach = np.asarray(reach, dtype=float)
        self.geometry = geometry
        self.T_flange_tcp = task.T_flange_tcp
        self.stroke = task.gripper.stroke

    def ptp(self, motion: str, q_from: np.ndarray, q_to: np.ndarray, holding: bool, opening: float) -> Trajectory:
        """A synchronous PTP motion, first sampled by its leading joint's reach (the replay refines it)."""
        delta = q_to - q_from
        duration = np.max(np.abs(delta) / self.robot.max_speed)

        def at(s: np.ndarray) -> Trajectory:
            q = q_from + s[:, None] * delta
            T = self.robot.fk(q) @ self.T_flange_tcp
            return Trajectory(motion, "PTP", q, T, np.diff(s) * duration, holding, np.full(len(s), opening), s=s, resample=at)

        return at(np.linspace(0.0, 1.0, max(int(np.ceil(np.abs(delta) @ self.reach / self.step)), 1) + 1))

    def fingers(self, motion: str, q: np.ndarray, T_tcp: np.ndarray, start: float, end: float, seat: float | None) -> Trajectory:
        """The fingers opening or closing from ``start`` to ``end`` [m] with the arm at rest; the tube is held throughout."""

        def at(s: np.ndarray) -> Trajectory:
            n = len(s)
            seats = None if seat is None else np.full(n, seat)
            return Trajectory(motion, "GRIPPER", np.repeat(q[None], n, axis=0), np.repeat(T_tcp[None], n, axis=0), np.diff(s) * GRIP_TIME, True,
                              start + s * (end - start), seat=seats, s=s, resample=at)  # fmt: skip

        return at(np.linspace(0.0, 1.0, max(int(np.ceil(abs(end - start) / self.step)), 1) + 1))

    def lift_path(self, index: int, point: ProgramPoint, reverse: bool = False) -> Trajectory:
        """The LIN lift of a point (or, ``reverse``, the descent along it), first sampled by ``step``
        of its height plus its α turn at joint 6's reach, and at the optimiser's samples. Its
        parameter is λ (the descent's 1 − λ)."""
        a0, a1 = point.alpha

        def at(s: np.ndarray) -> Trajectory:
            lam = 1.0 - s[::-1] if reverse else s
            alpha = a0 + lam * (a1 - a0)
            T_tcp = self.geometry.tcp_poses(np.array(index), alpha, lam)
            q, v = self.robot.ik_virtual(T_tcp @ self.geometry.T_tcp_flange, point.config)
            q = unwrap(np.concatenate([point.q[:1], q]), axis=0)[1:]  # continue from the program's branch
            dt = self.geometry.durations(alpha, lam)
            if reverse:
                return Trajectory("descend", "LIN", q[::-1], T_tcp[::-1], dt[::-1], False, np.full(len(s), self.stroke), point.config, v[::-1], s=s, resample=at)
            return Trajectory("lift", "LIN", q, T_tcp, dt, True, np.zeros(len(s)), point.config, v, seat=lam * self.task.lift_height, s=s, resample=at)

        n = max(int(np.ceil((self.task.lift_height + abs(a1 - a0) * self.reach[-1]) / self.step)), 1)
        lam = np.union1d(np.linspace(0.0, 1.0, n + 1), self.geometry.lam)
        return at(1.0 - lam[::-1] if reverse else lam)

    def plan_point(self, index: int, point: ProgramPoint, q_prev: np.ndarray) -> PointCycle:
        """Approach, descend, grip, lift and (when the task has a drop-off) place and release of one admissible point."""
        lift = self.lift_path(index, point)
        descend = self.lift_path(index, point, reverse=True)
        grip = self.fingers("grip", lift.q[0], lift.T_tcp[0], self.stroke, 0.0, seat=0.0)
        motions = [self.ptp("approach", q_prev, point.q[-1], holding=False, opening=self.stroke), descend, grip, lift]
        cycle = PointCycle(motions, lift, np.searchsorted(lift.s, self.geometry.lam))
        if self.task.T_base_place is not None:
            q_place, v = self.robot.solve_near(self.task.T_base_place @ self.geometry.T_tcp_flange, point.config, lift.q[-1])
            if v == 0.0:
                place = self.ptp("place", lift.q[-1], q_place, holding=True, opening=0.0)
                motions += [place, self.fingers("release", q_place, place.T_tcp[-1], 0.0, self.stroke, seat=None)]
            else:
                cycle.place_out_of_reach = abs(v)
        return cycle

    def retreat(self, q_from: np.ndarray) -> Trajectory:
        """The PTP home after the last point, fingers open."""
        return self.ptp("retreat", q_from, self.robot.home, holding=False, opening=self.stroke)
