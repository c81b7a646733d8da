"""What stands still in a cell: its fixed objects, and whether they, the tubes (where they stand
or will stand) or the open gripper interpenetrate. MuJoCo never collides two bodies welded to the
world, so no replay contact sees these: ``mj_geomDistance`` measures each pair
(:func:`static_overlaps`, the ``cell_overlap`` check; the placement's :func:`box_overlaps` and
:func:`arm_hits`)."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..model.geometry import matrix_to_quat, norm3, quat_to_matrix
from .scene import STATIC_TOUCH, CellModel


def static_objects(cell: CellModel) -> dict[str, np.ndarray]:
    """The cell's fixed objects and their collision geoms: ``box`` (floor, walls, table), a
    ``rack`` likewise, the pedestal, each obstacle, and each robot link welded to the world (its base)."""
    m = cell.model
    objects: dict[str, list[int]] = {}
    for g in np.flatnonzero((m.geom_contype > 0) | (m.geom_conaffinity > 0)):
        body = int(m.geom_bodyid[g])
        if body == 0:
            name = cell.geom_name(int(g))
            name = "box" if name.startswith("box_") or name == "table" else "rack" if name.startswith("rack_") else name
        elif m.body_weldid[body] == 0 and m.body_mocapid[body] < 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
        else:
            continue
        objects.setdefault(name, []).append(int(g))
    return {name: np.array(geoms) for name, geoms in objects.items()}


def static_overlaps(cell: CellModel, depth: float = STATIC_TOUCH, T_move: np.ndarray | None = None) -> list[tuple[str, str, float]]:
    """Pairs of fixed objects (:func:`static_objects`, and the standing tubes against all but
    the box they stand in) that interpenetrate by more than ``depth`` [m], with their signed
    distance [m]; a tube by its grid point, the deepest of an object's tubes with how many
    there are. MuJoCo never collides two bodies welded to the world, nor a standing tube with
    them, so no replay contact sees these: ``mj_geomDistance`` measures each pair.
    ``T_move`` ``(4, 4)``: the tubes moved by it (with the box, :func:`box_overlaps`)."""
    data = mujoco.MjData(cell.model)
    mujoco.mj_kinematics(cell.model, data)
    objects = list(static_objects(cell).items())
    found = []
    for i, (a, geoms_a) in enumerate(objects):
        for b, geoms_b in objects[i + 1 :]:
            distance = min(mujoco.mj_geomDistance(cell.model, data, int(ga), int(gb), 0.01, None) for ga in geoms_a for gb in geoms_b)
            if distance < -depth:
                found.append((a, b, float(distance)))
    return found + _tube_overlaps(cell, data, objects, depth, np.eye(4) if T_move is None else T_move)


def _tube_overlaps(cell: CellModel, data: mujoco.MjData, objects: list[tuple[str, np.ndarray]], depth: float, T_move: np.ndarray) -> list[tuple[str, str, float]]:
    """:func:`static_overlaps` of the tubes wherever they can stand (the box's moved by ``T_move``): the first tube slot
    posed at each tube that comes within bounding spheres of an object, in ``data``."""
    m, sc, slot = cell.model, cell.task.scene, int(cell.slot_geoms[0])
    home = cell.tube_home
    moved = home == "box"
    centres = cell.tube_pos.copy()
    centres[moved] = centres[moved] @ T_move[:3, :3].T + T_move[:3, 3]
    found = []
    for name, geoms in objects:
        gaps = np.min([norm3(*(centres - data.geom_xpos[g]).T) - m.geom_rbound[g] for g in geoms], axis=0) - np.hypot(sc.tube_radius, sc.tube_height / 2)
        overlaps = []
        for k in np.flatnonzero((gaps < 0.0) & (home != name)):  # (a tube stands on its own box's floor, within its walls: the task file's checks)
            data.geom_xpos[slot] = centres[k]
            data.geom_xmat[slot] = ((T_move[:3, :3] if moved[k] else np.eye(3)) @ quat_to_matrix(cell.tube_quat[k])).ravel()
            distance = min(mujoco.mj_geomDistance(m, data, int(g), slot, 0.01, None) for g in geoms)
            if distance < -depth:
                overlaps.append((float(distance), int(k)))
        if overlaps:
            distance, k = min(overlaps)
            more = f" (and {len(overlaps) - 1} more tubes)" if len(overlaps) > 1 else ""
            found.append((cell.tube_name(k) + more, name, distance))
    return found


def box_overlaps(cell: CellModel, T_base_box: np.ndarray) -> list[tuple[str, str, float]]:
    """:func:`static_overlaps` with the box (floor, walls and table) moved to the box frame
    ``T_base_box`` ``(4, 4)``; the model is restored afterwards."""
    m = cell.model
    geoms = static_objects(cell)["box"]
    pos, quat, same = m.geom_pos[geoms].copy(), m.geom_quat[geoms].copy(), m.geom_sameframe[geoms].copy()
    T = np.zeros((len(geoms), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = Rotation.from_quat(quat, scalar_first=True).as_matrix(), pos, 1.0
    moved = T_base_box @ np.linalg.inv(cell.task.T_base_box) @ T
    try:  # the compiler marked geoms aligned with the world "same frame": MuJoCo would ignore their new orientation
        m.geom_pos[geoms], m.geom_quat[geoms], m.geom_sameframe[geoms] = moved[:, :3, 3], matrix_to_quat(moved[:, :3, :3]), 0
        return static_overlaps(cell, T_move=T_base_box @ np.linalg.inv(cell.task.T_base_box))
    finally:
        m.geom_pos[geoms], m.geom_quat[geoms], m.geom_sameframe[geoms] = pos, quat, same


def arm_hits(cell: CellModel, q: np.ndarray) -> np.ndarray:
    """Whether the arm or the open gripper interpenetrates a fixed object of the cell
    (:func:`static_objects`) or itself (the pairs the model does not exclude) at joint
    values ``q`` ``(N, 6)`` [rad]; ``(N,)`` bool. No tube stands and none is held."""
    m, d = cell.model, mujoco.MjData(cell.model)
    fixed = np.zeros(m.ngeom, bool)
    for geoms in static_objects(cell).values():
        fixed[geoms] = True
    moving = cell.moving_geoms & (m.geom_contype > 0)
    moving[cell.carried_geoms] = False
    d.qpos[cell.finger_qpos] = cell.task.gripper.stroke
    hits = np.zeros(len(q), bool)
    for i, qi in enumerate(np.asarray(q, dtype=float)):
        d.qpos[cell.qpos_adr] = qi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if not d.ncon:
            continue
        contacts = d.contact  # (building it costs ~0.1 ms: only where there are contacts, and classified only where one interpenetrates)
        dist = contacts.dist[: d.ncon]
        if dist.min() < 0.0:
            g1, g2 = contacts.geom[: d.ncon, 0], contacts.geom[: d.ncon, 1]
            hits[i] = bool(np.any((dist < 0.0) & ((fixed[g1] | moving[g1]) & moving[g2] | moving[g1] & fixed[g2])))
    return hits
