"""The MuJoCo cell: contents, contact groups, and a clean home pose."""

import mujoco
import numpy as np

from vjsim.scene import build_cell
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


def test_cell_contents_and_groups():
    task = parse_task_text(TASK, "cell.toml")
    cell = build_cell(task)
    m = cell.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]
    assert len(cell.tube_geoms) == len(cell.tube_visuals) == 12
    for g in ("box_floor", "box_wall_x0", "box_wall_x1", "box_wall_y0", "box_wall_y1", "table", "obstacle_0", "tool_arm", "tool_finger_left"):
        assert g in names
    obstacle = names.index("obstacle_0")
    assert np.allclose(m.geom_size[obstacle], [0.05, 0.1, 0.15])
    # tubes stand on the floor with their tops at the grid points (box frame z = 0)
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    tops = data.geom_xpos[cell.tube_geoms] + np.array([0, 0, task.scene.tube_height / 2])
    corners = task.T_base_box[:3, 3]
    assert np.allclose(tops[0], corners, atol=1e-12) and np.allclose(tops[-1], corners + [0.12, 0.12, 0.0], atol=1e-12)
    # contact groups: tubes never touch the environment, the robot touches everything
    for g in cell.tube_geoms:
        assert (m.geom_contype[g], m.geom_conaffinity[g]) == (4, 5)
    assert (m.geom_contype[names.index("box_floor")], m.geom_conaffinity[names.index("box_floor")]) == (2, 1)
    assert all(m.geom_contype[v] == 0 and m.geom_conaffinity[v] == 0 for v in cell.tube_visuals)
    # the tcp site is the task's tool frame on the flange
    data.qpos[cell.qpos_adr] = cell.robot.home
    mujoco.mj_kinematics(m, data)
    T = cell.robot.fk(cell.robot.home) @ task.T_flange_tcp
    assert np.allclose(data.site_xpos[cell.tcp_site], T[:3, 3], atol=1e-12)
    assert np.allclose(data.site_xmat[cell.tcp_site].reshape(3, 3), T[:3, :3], atol=1e-12)


def test_home_pose_is_free_of_contacts_and_validation_cell_is_lean():
    for name in ("paper_box", "kr6_box"):
        task = load_task(builtin_task_path(name))
        full, lean = build_cell(task), build_cell(task, visuals=False)
        assert lean.model.ngeom == full.model.ngeom - task.n_points - 1  # no tube visuals, no ground
        data = mujoco.MjData(lean.model)
        data.qpos[lean.qpos_adr] = lean.robot.home
        mujoco.mj_forward(lean.model, data)
        assert data.ncon == 0, name
