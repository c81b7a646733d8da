"""The MuJoCo cell, assembled with ``mujoco.MjSpec`` from the robot's MJCF file and the task.

Contents: the robot on its pedestal, a gripper on the flange (mount, arm to the TCP, two
fingers either side of the tube top, a ``tcp`` site at the task's tool frame), the box (floor and
four walls) on a table slab, one tube per grid point, the task's obstacles, and one free
"carried tube" that stands in for the tube being held (the gripped tube's own geom is switched
off while it travels; the replay only poses it, it is never simulated). Contact filtering by bit masks:

========  =======  ===========  ===========================================
group     contype  conaffinity  collides with
========  =======  ===========  ===========================================
robot     1        1            robot (non-adjacent links), env, tubes
env       2        1            robot
tubes     4        5            robot, tubes
========  =======  ===========  ===========================================

so tubes standing on the floor or touching a wall are no contacts, and everything that matters
is. Inside the wrist (links 4–6 and the gripper) contacts are excluded: design clearances.
Visual geoms (group 2) never collide; tubes have capsule collision geoms and cylinder visuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from .mjcf import WRIST_BODIES, model_path
from .robots import Robot, load_robot
from .task import Task

ROBOT, ENV, TUBES = (1, 1), (2, 1), (4, 5)  # (contype, conaffinity)
PARK = np.array([0.0, 0.0, -50.0])  # where the carried tube waits when nothing is held [m]
FINGER_GAP = 0.001  # clearance between a finger and the tube [m]
FINGER = np.array([0.004, 0.0015, 0.012])  # finger half sizes: along x, thickness, along the tube [m]
TUBE_RGBA = np.array([0.75, 0.85, 0.95, 1.0])


@dataclass
class CellModel:
    """The compiled cell and the ids the replay needs.

    ``joint_ids`` and ``qpos_adr`` ``(6,)`` ids and qpos addresses of joint_1..6; ``tcp_site`` id; ``tube_geoms`` /
    ``tube_visuals`` ``(P,)`` static tube geom ids in grid order (no visuals: empty); ``carried_qpos``
    the qpos address of the carried tube's free joint (position, then quaternion w, x, y, z)
    and ``carried_geoms`` its geom ids; ``gripper_geoms`` the gripper's geom ids.
    """

    model: mujoco.MjModel
    robot: Robot
    task: Task
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    tcp_site: int
    tube_geoms: np.ndarray
    tube_visuals: np.ndarray
    carried_qpos: int
    carried_geoms: np.ndarray
    gripper_geoms: np.ndarray

    def geom_name(self, geom: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"geom {geom}"

    def tube_poses(self, T_base_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions ``(..., 3)`` and quaternions (w, x, y, z) ``(..., 4)`` of a tube held with its top
        at the TCP (its axis along the tool z axis) for TCP poses ``(..., 4, 4)``."""
        half = 0.5 * self.task.scene.tube_height
        return T_base_tcp[..., :3, 3] + half * T_base_tcp[..., :3, 2], _quat(T_base_tcp[..., :3, :3])


def _quat(R: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) ``(..., 4)`` of rotation matrices ``(..., 3, 3)``."""
    R = np.asarray(R, dtype=float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return np.roll(xyzw, 1, axis=-1).reshape(R.shape[:-2] + (4,))


def _set_group(geom, group: tuple[int, int]) -> None:
    geom.contype, geom.conaffinity = group


def _add_box(body, name: str, centre, half_size, group, rgba, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    geom = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(centre), size=list(half_size), quat=list(quat), rgba=list(rgba))
    _set_group(geom, group)
    geom.group = 1


def _add_gripper(spec: mujoco.MjSpec, robot: Robot, task: Task) -> None:
    flange = spec.body("link_6")
    tool = flange.add_body(name="tool", pos=[0.0, 0.0, robot.opw.c4])
    T = task.T_flange_tcp
    tcp, z = T[:3, 3], T[:3, 2]
    radius = 0.012
    mount = tool.add_geom(name="tool_mount", type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=[0, 0, 0, 0, 0, 0.02], size=[0.03, 0, 0], rgba=[0.3, 0.3, 0.3, 1])
    top = tcp - 0.03 * z  # the arm ends 30 mm above the TCP, over the tube
    arm = tool.add_geom(name="tool_arm", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0.02, *top], size=[radius, 0, 0], rgba=[0.3, 0.3, 0.3, 1])
    for geom in (mount, arm):
        _set_group(geom, ROBOT)
    fingers = tool.add_body(name="fingers", pos=list(tcp), quat=list(_quat(T[:3, :3])))
    offset = task.scene.tube_radius + FINGER_GAP + FINGER[1]
    palm = fingers.add_geom(
        name="tool_palm", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, -0.03 + 0.004], size=[0.008, offset + FINGER[1], 0.004], rgba=[0.2, 0.2, 0.2, 1]
    )
    _set_group(palm, ROBOT)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = fingers.add_geom(
            name=f"tool_finger_{side}", type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[0.0, sign * offset, FINGER[2] - 0.026], size=list(FINGER), rgba=[0.2, 0.2, 0.2, 1],
        )  # fmt: skip
        _set_group(finger, ROBOT)
    fingers.add_site(name="tcp", size=[0.004, 0, 0], rgba=[0, 1, 0, 1], group=4)
    for wrist in WRIST_BODIES[:2]:
        for gripper in ("tool", "fingers"):
            spec.add_exclude(bodyname1=wrist, bodyname2=gripper)
    spec.add_exclude(bodyname1="link_6", bodyname2="fingers")


def _add_box_and_tubes(spec: mujoco.MjSpec, task: Task, visuals: bool) -> None:
    sc = task.scene
    C = task.T_base_box
    box = spec.worldbody.add_body(name="box", pos=list(C[:3, 3]), quat=list(_quat(C[:3, :3])))
    nx, ny = task.count
    length = np.array([(nx - 1) * task.pitch[0], (ny - 1) * task.pitch[1]])
    lo, hi = -np.full(2, sc.wall_margin), length + sc.wall_margin
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    t = 0.004  # wall and floor thickness
    floor_z = -sc.tube_height
    wall = [0.45, 0.35, 0.25, 1.0]
    _add_box(box, "box_floor", [*centre, floor_z - t / 2], [*(half + t), t / 2], ENV, wall)
    _add_box(box, "table", [*centre, floor_z - t - 0.015], [*(half + 0.1), 0.015], ENV, [0.6, 0.6, 0.55, 1])
    z = floor_z + sc.wall_height / 2
    for name, c, h in (
        ("box_wall_x0", [lo[0] - t / 2, centre[1], z], [t / 2, half[1] + t, sc.wall_height / 2]),
        ("box_wall_x1", [hi[0] + t / 2, centre[1], z], [t / 2, half[1] + t, sc.wall_height / 2]),
        ("box_wall_y0", [centre[0], lo[1] - t / 2, z], [half[0], t / 2, sc.wall_height / 2]),
        ("box_wall_y1", [centre[0], hi[1] + t / 2, z], [half[0], t / 2, sc.wall_height / 2]),
    ):
        _add_box(box, name, c, h, ENV, wall)
    capsule = [sc.tube_radius, sc.tube_height / 2 - sc.tube_radius, 0]
    for k, l in task.grid_indices():
        pos = [k * task.pitch[0], l * task.pitch[1], -sc.tube_height / 2]
        geom = box.add_geom(name=f"tube_{k}_{l}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, pos=pos, size=capsule, group=3)
        _set_group(geom, TUBES)
        if not visuals:
            continue
        visual = box.add_geom(name=f"tube_{k}_{l}_visual", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=pos,
                              size=[sc.tube_radius, sc.tube_height / 2, 0], rgba=list(TUBE_RGBA), group=2)  # fmt: skip
        _set_group(visual, (0, 0))
    # a free joint, not a mocap body: MuJoCo never collides two bodies welded to the world
    carried = spec.worldbody.add_body(name="carried_tube", pos=list(PARK))
    carried.add_freejoint(name="carried_tube")
    geom = carried.add_geom(name="carried_tube", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=capsule, group=3)
    _set_group(geom, TUBES)
    visual = carried.add_geom(name="carried_tube_visual", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                              size=[sc.tube_radius, sc.tube_height / 2, 0], rgba=list(TUBE_RGBA), group=2)  # fmt: skip
    _set_group(visual, (0, 0))


def build_cell(task: Task, visuals: bool = True) -> CellModel:
    """Compile the cell of ``task``.

    ``visuals=False`` leaves out the tubes' visual cylinders: they double the cost of MuJoCo's
    broad phase and only the renderer needs them.
    """
    robot = load_robot(task.robot)
    spec = mujoco.MjSpec.from_file(str(model_path(robot.name)))
    _add_gripper(spec, robot, task)
    _add_box_and_tubes(spec, task, visuals)
    for i, obstacle in enumerate(task.scene.obstacles):
        T = obstacle.T_base_obstacle
        _add_box(spec.worldbody, f"obstacle_{i}", T[:3, 3], np.asarray(obstacle.size) / 2, ENV, [0.5, 0.5, 0.8, 1], _quat(T[:3, :3]))
    if task.T_base_place is not None:
        spec.worldbody.add_site(name="place", pos=list(task.T_base_place[:3, 3]), size=[0.01, 0, 0], rgba=[0, 0.6, 1, 1], group=4)
    light = spec.worldbody.add_light(name="sun", pos=[0, 0, 3], dir=[-0.3, -0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    light.diffuse, light.ambient, light.castshadow = [0.5, 0.5, 0.5], [0.1, 0.1, 0.1], False
    if visuals:  # the floor under the cell, for the renderer
        floor = min(-0.4, float(task.T_base_box[2, 3]) - task.scene.tube_height - 0.05)
        ground = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[0, 0, floor], size=[4, 4, 0.1], rgba=[0.32, 0.34, 0.38, 1], group=2)
        _set_group(ground, (0, 0))
    model = spec.compile()

    def geom_id(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

    names = [f"tube_{k}_{l}" for k, l in task.grid_indices()]
    gripper_bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("tool", "fingers")}
    carried_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "carried_tube")
    joints = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint_{j}") for j in range(1, 7)])
    return CellModel(
        model=model,
        robot=robot,
        task=task,
        joint_ids=joints,
        qpos_adr=model.jnt_qposadr[joints],
        tcp_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp"),
        tube_geoms=np.array([geom_id(n) for n in names]),
        tube_visuals=np.array([geom_id(n + "_visual") for n in names]) if visuals else np.zeros(0, int),
        carried_qpos=int(model.jnt_qposadr[model.body_jntadr[carried_body]]),
        carried_geoms=np.flatnonzero(model.geom_bodyid == carried_body),
        gripper_geoms=np.flatnonzero(np.isin(model.geom_bodyid, list(gripper_bodies))),
    )
