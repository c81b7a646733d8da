"""An independent dense replay, to hold the replay's verdicts against.

It shares the planned motions with :mod:`vjsim.cell.replay` (the paths and timings are what is proven),
and nothing of how the replay samples and measures them: every standing tube is in the cell
(one tube slot per tube, no pool: a rack's slots join as the tubes are put in), every collider carries the clearance as its margin (no
lookahead), no glides and no distance bound: each motion is sampled so that no point moves more
than ``step`` between two samples by the crudest bound there is, Σ_j |Δq_j|·reach_j plus the
fingers' travel (:attr:`vjsim.cell.scene.CellModel.reach`), and MuJoCo measures every sample.
"""

from __future__ import annotations

import mujoco
import numpy as np

from vjsim.cell.replay import CLEARANCE_TOLERANCE
from vjsim.cell.scene import TUBES, build_cell, tube_count
from vjsim.plan.cycle import CyclePlanner
from vjsim.plan.lift import LiftGeometry

DENSE_STEP = 2e-4  # [m]


def dense_failures(program, robot, points: list[int], step: float = DENSE_STEP) -> dict[int, set[frozenset[str]]]:
    """For each grid point of ``points`` (flat indices of admissible points) the pairs of bodies
    closer than the clearance anywhere in its cycle (the retreat home with the program's last
    admissible point), found at samples no body point travels more than ``step`` [m] apart."""
    task = program.task
    cell = build_cell(task, robot, visuals=False, pool=tube_count(task))
    model, data = cell.model, mujoco.MjData(cell.model)
    data.mocap_pos[cell.slot_mocap], data.mocap_quat[cell.slot_mocap] = cell.tube_pos, cell.tube_quat
    box = cell.slot_bodies[: task.n_points]  # (a rack's slots stay empty until a tube is put in)
    model.body_contype[box], model.body_conaffinity[box] = TUBES
    tube_of_geom = {int(g): j for j, g in enumerate(cell.slot_geoms)}
    planner = CyclePlanner(task, robot, LiftGeometry.from_task(task), 0.01, cell.reach)
    admissible = [i for i, p in enumerate(program.points) if p.admissible]
    wanted, found = set(points), {i: set() for i in points}
    q = robot.home.copy()

    def name(geom: int) -> str:
        return cell.tube_name(tube_of_geom[geom]) if geom in tube_of_geom else cell.body_name(geom)

    def measure(t, into: set) -> None:
        bound = np.abs(np.diff(t.q, axis=0)) @ cell.reach + np.abs(np.diff(t.opening))
        t = t.refined(np.maximum(np.ceil(bound / step), 1).astype(int))
        for i in range(len(t.q)):
            cell.pose(data, t.q[i], t.opening[i], t.T_tcp[i], t.holding)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            seated = t.seat is not None and t.seat[i] <= cell.clearance * (1 + 1e-6)
            for c in range(data.ncon):
                g1, g2 = (int(g) for g in data.contact.geom[c])
                if seated and (g1 in cell.floor_geoms or g2 in cell.floor_geoms) and (g1 in cell.carried_geoms or g2 in cell.carried_geoms):
                    continue  # the gripped tube on the floor it stood on
                if data.contact.dist[c] < cell.clearance - CLEARANCE_TOLERANCE:
                    into.add(frozenset((name(g1), name(g2))))

    for i in admissible:
        cycle = planner.plan_point(i, program.points[i], q)
        for motion in cycle.motions:
            if motion.motion == "grip":  # the tube leaves its slot: the carried tube stands in for it
                model.body_contype[cell.slot_bodies[i]] = model.body_conaffinity[cell.slot_bodies[i]] = 0
            elif motion.motion == "withdraw":  # the tube stands in its rack slot
                model.body_contype[cell.slot_bodies[task.n_points + i]], model.body_conaffinity[cell.slot_bodies[task.n_points + i]] = TUBES
            if i in wanted:
                measure(motion, found[i])
        q = cycle.motions[-1].q[-1]
    if admissible and admissible[-1] in wanted:
        for leg in planner.retreat(q, 0.0, program.via_retreat):
            measure(leg, found[admissible[-1]])
    return found
