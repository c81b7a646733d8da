"""Step-by-step replay of a program in the MuJoCo cell, with the checks that prove it.

The motions are those of :mod:`vjsim.cycle` (approach, lift, place, retreat), interpolated every
``step`` metres.

Checks at every step (first occurrence per check and motion is reported, with a count):
``joint_limit`` against the model's ``jnt_range``; ``collision`` from MuJoCo contacts deeper than
:data:`PENETRATION` (robot and gripper against box, walls, tubes, table, obstacles and non-adjacent
links; the carried tube against everything but the fingers); ``tcp_error`` of the model's ``tcp``
site against the commanded pose (:data:`TCP_TOLERANCE`); ``joint_speed`` at the programmed speed
against the robot's maximum; ``discontinuity`` for a configuration change, a joint step over
:data:`JUMP` or program joint values that differ from the interpolated motion at its samples.
Points the optimiser could not make admissible fail as ``not_admissible`` and are not run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .cycle import CyclePlanner, Trajectory
from .geometry import rotation_angle_between
from .program import Program, ProgramPoint
from .scene import PARK, CellModel, build_cell

TCP_TOLERANCE = 1e-6  # [m] and [rad]
PENETRATION = 1e-5  # contact depth that counts as a collision [m]
JUMP = np.radians(10.0)  # joint step that is a jump, not a motion [rad]
SAMPLE_TOLERANCE = 1e-6  # program q against the replayed motion at its samples [rad]
LIMIT_TOLERANCE = 1e-9  # [rad]


@dataclass
class Failure:
    """One failed check: its name, the motion, the first failing step of that motion, a sentence."""

    check: str
    motion: str
    step: int
    detail: str

    def to_dict(self) -> dict:
        return {"check": self.check, "motion": self.motion, "step": self.step, "detail": self.detail}


@dataclass
class PointReport:
    """The result of one grid point: its failures (none: passed) and the steps replayed."""

    index: tuple[int, int]
    failures: list[Failure] = field(default_factory=list)
    steps: int = 0

    @property
    def passed(self) -> bool:
        return not self.failures

    def fail(self, check: str, motion: str, steps: np.ndarray, detail: str) -> None:
        """Record a check that failed at the motion steps ``steps`` (non-empty int array)."""
        more = f" (first of {len(steps)} steps)" if len(steps) > 1 else ""
        self.failures.append(Failure(check, motion, int(steps[0]), detail + more))


@dataclass
class Replay:
    """The whole replay: a report per grid point, and totals."""

    points: list[PointReport]
    steps: int
    seconds: float

    @property
    def passed(self) -> bool:
        return all(p.passed for p in self.points)


class Replayer:
    """Runs trajectories through the MuJoCo cell and checks every step."""

    def __init__(self, cell: CellModel, step: float):
        self.cell = cell
        self.robot = cell.robot
        self.model = cell.model
        self.data = mujoco.MjData(cell.model)
        self.planner = CyclePlanner(cell.task, step)
        self.jnt_range = cell.model.jnt_range[cell.joint_ids].copy()
        self.ignore_pairs = {(int(a), int(b)) for a in cell.gripper_geoms for b in cell.carried_geoms}
        self.ignore_pairs |= {(b, a) for a, b in self.ignore_pairs}

    # -- checks -------------------------------------------------------------------------------
    def check(self, trajectory: Trajectory, report: PointReport) -> np.ndarray:
        """Run a trajectory through MuJoCo and record failures; returns its last joint values."""
        t, m, d, cell = trajectory, self.model, self.data, self.cell
        motion = t.motion
        lo, hi = self.jnt_range[:, 0], self.jnt_range[:, 1]
        outside = np.flatnonzero(np.any((t.q < lo - LIMIT_TOLERANCE) | (t.q > hi + LIMIT_TOLERANCE), axis=1))
        if outside.size:
            q = t.q[outside[0]]
            j = int(np.argmax(np.maximum(lo - q, q - hi)))
            report.fail("joint_limit", motion, outside, f"A{j + 1} at {np.degrees(q[j]):.2f} deg outside [{np.degrees(lo[j]):.1f}, {np.degrees(hi[j]):.1f}]")
        if len(t.q) > 1:
            step = np.abs(np.diff(t.q, axis=0))
            speed = step / np.maximum(t.dt, 1e-12)[:, None]
            fast = np.flatnonzero(np.any(speed > self.robot.max_speed * (1 + 1e-6), axis=1))
            if fast.size:
                j = int(np.argmax(speed[fast[0]] / self.robot.max_speed))
                report.fail("joint_speed", motion, fast + 1,
                            f"A{j + 1} at {np.degrees(speed[fast[0], j]):.0f} deg/s, max {np.degrees(self.robot.max_speed[j]):.0f} deg/s")  # fmt: skip
            jumps = np.flatnonzero(np.any(step > JUMP, axis=1))
            if jumps.size:
                j = int(np.argmax(step[jumps[0]]))
                report.fail("discontinuity", motion, jumps + 1, f"A{j + 1} jumps {np.degrees(step[jumps[0], j]):.1f} deg in one step")
        if t.config is not None:
            changed = np.flatnonzero(self.robot.configuration(t.q) != t.config)
            if changed.size:
                report.fail("discontinuity", motion, changed, f"configuration changes from {t.config} to {int(self.robot.configuration(t.q[changed[0]]))}")
        # MuJoCo: tracking and contacts, step by step
        tcp_pos = np.empty((len(t.q), 3))
        tcp_rot = np.empty((len(t.q), 3, 3))
        contacts: dict[tuple[str, str], list[int]] = {}
        depth: dict[tuple[str, str], float] = {}
        if t.holding:
            tube_pos, tube_quat = cell.tube_poses(t.T_tcp)
        for i, q in enumerate(t.q):
            d.qpos[cell.qpos_adr] = q
            if t.holding:
                d.qpos[cell.carried_qpos : cell.carried_qpos + 3] = tube_pos[i]
                d.qpos[cell.carried_qpos + 3 : cell.carried_qpos + 7] = tube_quat[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            tcp_pos[i] = d.site_xpos[cell.tcp_site]
            tcp_rot[i] = d.site_xmat[cell.tcp_site].reshape(3, 3)
            if not d.ncon:  # (building d.contact costs ~0.1 ms, so only when there are contacts)
                continue
            for c in d.contact[: d.ncon]:
                if c.dist < -PENETRATION and (c.geom1, c.geom2) not in self.ignore_pairs:
                    pair = (cell.geom_name(c.geom1), cell.geom_name(c.geom2))
                    contacts.setdefault(pair, []).append(i)
                    depth[pair] = max(depth.get(pair, 0.0), -c.dist)
        for pair, steps in contacts.items():
            report.fail("collision", motion, np.unique(steps), f"{pair[0]} hits {pair[1]}, {depth[pair] * 1e3:.2f} mm deep")
        dp = np.linalg.norm(tcp_pos - t.T_tcp[:, :3, 3], axis=-1)
        dr = rotation_angle_between(tcp_rot, t.T_tcp[:, :3, :3])
        off = np.flatnonzero((dp > TCP_TOLERANCE) | (dr > TCP_TOLERANCE))
        if off.size:
            i = off[0]
            reach = "" if t.v is None or t.v[i] == 0 else f"; commanded pose out of reach by {abs(t.v[i]) * 1e3:.2f} mm"
            report.fail("tcp_error", motion, off, f"tcp {dp[i] * 1e3:.4f} mm and {np.degrees(dr[i]):.5f} deg from the commanded pose{reach}")
        report.steps += len(t.q)
        return t.q[-1]

    def hold(self, point_index: int | None) -> None:
        """Grip the tube of a grid point (its standing geom is switched off), or release (None)."""
        m, cell = self.model, self.cell
        if point_index is None:
            self.data.qpos[cell.carried_qpos : cell.carried_qpos + 3] = PARK
            return
        g = cell.tube_geoms[point_index]
        m.geom_contype[g] = m.geom_conaffinity[g] = 0
        if len(cell.tube_visuals):
            m.geom_rgba[cell.tube_visuals[point_index], 3] = 0.0

    # -- the unload --------------------------------------------------------------------------
    def run_point(self, index: int, point: ProgramPoint, q_prev: np.ndarray, report: PointReport) -> np.ndarray:
        cycle = self.planner.plan_point(index, point, q_prev)
        lift, samples = cycle.lift, cycle.samples
        wrong = np.flatnonzero(np.abs(lift.q[samples] - point.q).max(axis=-1) > SAMPLE_TOLERANCE)
        if wrong.size:
            j = int(np.argmax(np.abs(lift.q[samples[wrong[0]]] - point.q[wrong[0]])))
            report.fail("discontinuity", "lift", samples[wrong], f"program q at sample {wrong[0]} differs from the interpolated lift at A{j + 1} "
                        f"by {np.degrees(abs(lift.q[samples[wrong[0]], j] - point.q[wrong[0], j])):.4f} deg")  # fmt: skip
        dp = np.linalg.norm(point.poses[:, :3, 3] - lift.T_tcp[samples, :3, 3], axis=-1)
        dr = rotation_angle_between(point.poses[:, :3, :3], lift.T_tcp[samples, :3, :3])
        bad = np.flatnonzero((dp > TCP_TOLERANCE) | (dr > TCP_TOLERANCE))
        if bad.size:
            report.fail("tcp_error", "lift", samples[bad], f"program pose at sample {bad[0]} is {dp[bad[0]] * 1e3:.3f} mm and "
                        f"{np.degrees(dr[bad[0]]):.4f} deg from the lift of its task and alpha")  # fmt: skip
        if cycle.place_out_of_reach:
            report.fail("tcp_error", "place", np.array([0]),
                        f"the drop-off is out of reach in configuration {point.config} by {cycle.place_out_of_reach * 1e3:.1f} mm")  # fmt: skip
        q = q_prev
        for motion in cycle.motions:
            if motion.holding:
                self.hold(index)
            q = self.check(motion, report)
        self.hold(None)
        return q


def replay_program(program: Program, step: float = 1e-3, cell: CellModel | None = None) -> Replay:
    """Replay every point of ``program`` in its task's cell; ``step`` is the LIN step [m].

    ``cell``: an already built cell of the program's task (default: built here, without visuals).
    The replay switches off the tubes it takes out, so a cell serves one replay.
    """
    start = time.perf_counter()
    cell = cell or build_cell(program.task, visuals=False)
    replayer = Replayer(cell, step)
    q = cell.robot.home.copy()
    reports = []
    last = None
    for index, point in enumerate(program.points):
        report = PointReport(point.index)
        reports.append(report)
        if not point.admissible:
            report.fail("not_admissible", "lift", np.array([0]), f"the optimiser found no admissible lift: {point.reason()}")
            continue
        q = replayer.run_point(index, point, q, report)
        last = report
    if last is not None:
        replayer.check(replayer.planner.ptp("retreat", q, cell.robot.home, holding=False), last)
    return Replay(reports, sum(r.steps for r in reports), time.perf_counter() - start)
