"""The MuJoCo cell: contents, contact groups, the gripper, the reach bound, a clean home pose."""

import mujoco
import numpy as np

from vjsim.robots import load_robot
from vjsim.scene import CARRIED, ENV, ROBOT, TUBES, build_cell
from vjsim.task import builtin_task_path, load_task, parse_task_text

TASK = """robot = "kr6r700sixx"
[tool]
xyz = [120.0, 0.0, 100.0]
[box]
xyz = [300.0, -60.0, 0.0]
count = [3, 4]
pitch = [60.0, 40.0]
[lift]
height = 100.0
[[scene.obstacle]]
xyz = [0.0, 500.0, 100.0]
size = [100.0, 200.0, 300.0]
[place]
xyz = [0.0, 450.0, 150.0]
abc = [0.0, 0.0, 180.0]
"""


def _collides(a, b):
    return bool((a[0] & b[1]) or (b[0] & a[1]))


def test_contact_groups_say_who_touches_whom():
    assert _collides(ROBOT, ROBOT) and _collides(ROBOT, ENV) and _collides(ROBOT, TUBES) and _collides(ROBOT, CARRIED)
    assert _collides(CARRIED, ENV) and _collides(CARRIED, TUBES)  # the held tube hits walls, floor, obstacles, neighbours
    assert not _collides(TUBES, ENV)  # standing tubes ignore the box they stand in


def test_cell_contents_and_groups():
    task = parse_task_text(TASK, "cell.toml")
    cell = build_cell(task, load_robot(task.robot))
    m = cell.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]
    assert len(cell.tube_geoms) == len(cell.tube_visuals) == 12
    for g in ("box_floor", "box_wall_x0", "box_wall_x1", "box_wall_y0", "box_wall_y1", "table", "obstacle_0", "pedestal",
              "gripper_adapter", "gripper_housing", "gripper_finger_left", "gripper_finger_right", "link_2_collision_0"):  # fmt: skip
        assert g in names, g
    obstacle = names.index("obstacle_0")
    assert np.allclose(m.geom_size[obstacle], [0.05, 0.1, 0.15])
    assert np.allclose(m.geom_size[names.index("pedestal")], [0.15, 0.15, 0.2])
    # every collider carries the clearance as its margin
    colliders = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert np.allclose(m.geom_margin[colliders], task.scene.clearance)
    # tubes stand on the floor with their tops at the grid points (box frame z = 0)
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    tops = data.geom_xpos[cell.tube_geoms] + np.array([0, 0, task.scene.tube_height / 2])
    corners = task.T_base_box[:3, 3]
    assert np.allclose(tops[0], corners, atol=1e-12) and np.allclose(tops[-1], corners + [0.12, 0.12, 0.0], atol=1e-12)
    for g in cell.tube_geoms:
        assert (m.geom_contype[g], m.geom_conaffinity[g]) == TUBES
    assert all(m.geom_contype[v] == 0 and m.geom_conaffinity[v] == 0 for v in cell.tube_visuals)
    # the tcp site is the task's tool frame on the flange
    data.qpos[cell.qpos_adr] = cell.robot.home
    mujoco.mj_kinematics(m, data)
    T = cell.robot.fk(cell.robot.home) @ task.T_flange_tcp
    assert np.allclose(data.site_xpos[cell.tcp_site], T[:3, 3], atol=1e-12)
    assert np.allclose(data.site_xmat[cell.tcp_site].reshape(3, 3), T[:3, :3], atol=1e-12)


def test_fingers_grip_below_the_tube_top_and_open_by_the_stroke():
    task = parse_task_text(TASK, "cell.toml")
    cell = build_cell(task, load_robot(task.robot))
    m, data = cell.model, mujoco.MjData(cell.model)
    g = task.gripper
    finger = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "gripper_finger_left")
    for opening in (0.0, g.stroke):
        data.qpos[cell.qpos_adr] = cell.robot.home
        data.qpos[cell.finger_qpos] = opening
        mujoco.mj_kinematics(m, data)
        T_tcp = np.eye(4)
        T_tcp[:3, :3], T_tcp[:3, 3] = data.site_xmat[cell.tcp_site].reshape(3, 3), data.site_xpos[cell.tcp_site]
        centre = np.linalg.inv(T_tcp) @ np.append(data.geom_xpos[finger], 1.0)
        # inner face at the tube radius plus the opening, the tip grip_depth below the tube top
        assert np.isclose(abs(centre[1]) - g.finger_thickness / 2, task.scene.tube_radius + opening, atol=1e-12)
        assert np.isclose(centre[2] + g.finger_length / 2, g.grip_depth, atol=1e-12)


def test_reach_bounds_every_body_point_travel():
    """Turning one joint by a small angle moves no collider vertex more than angle · reach."""
    task = parse_task_text(TASK, "cell.toml")
    robot = load_robot(task.robot)
    cell = build_cell(task, robot)
    m, data = cell.model, mujoco.MjData(cell.model)
    rng = np.random.default_rng(3)
    mesh_geoms = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and (m.geom_contype[g] or m.geom_conaffinity[g])]

    def vertices(q):
        data.qpos[cell.qpos_adr] = q
        data.qpos[cell.finger_qpos] = task.gripper.stroke
        mujoco.mj_kinematics(m, data)
        out = []
        for g in mesh_geoms:
            mesh = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
            out.append(data.geom_xpos[g] + v @ data.geom_xmat[g].reshape(3, 3).T)
        return np.vstack(out)

    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = 1e-3
            moved = np.linalg.norm(vertices(q + dq) - vertices(q), axis=-1).max()
            assert moved <= 1e-3 * cell.reach[j] * (1 + 1e-6)


def test_home_pose_is_free_of_contacts_and_validation_cell_is_lean():
    for name in ("paper_box", "kr6_box"):
        task = load_task(builtin_task_path(name))
        robot = load_robot(task.robot)
        full, lean = build_cell(task, robot), build_cell(task, robot, visuals=False)
        assert lean.model.ngeom == full.model.ngeom - task.n_points - 1  # no tube visuals, no ground
        data = mujoco.MjData(lean.model)
        data.qpos[lean.qpos_adr] = lean.robot.home
        data.qpos[lean.finger_qpos] = task.gripper.stroke
        mujoco.mj_forward(lean.model, data)
        assert all(c.dist >= task.scene.clearance for c in data.contact[: data.ncon]), name
