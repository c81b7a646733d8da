"""MJCF models: generated text matches the shipped files, FK agrees with MuJoCo, models step cleanly."""

import mujoco
import numpy as np
import pytest

import vjsim
from vjsim.mjcf import model_path, robot_mjcf


@pytest.mark.parametrize("name", vjsim.robot_names())
def test_shipped_file_is_the_generated_model(name):
    assert model_path(name).read_text() == robot_mjcf(vjsim.load_robot(name))


@pytest.mark.parametrize("name", vjsim.robot_names())
def test_attachment_site_equals_fk_and_ranges_equal_limits(name):
    robot = vjsim.load_robot(name)
    model = mujoco.MjModel.from_xml_path(str(model_path(name)))
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "attachment_site")
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint_{j}") for j in range(1, 7)]
    assert np.array_equal(model.jnt_range[joints], np.stack([robot.lower, robot.upper], axis=-1))
    assert [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(model.nu)] == [f"joint_{j}" for j in range(1, 7)]
    for q in np.random.default_rng(1).uniform(robot.lower, robot.upper, size=(300, 6)):
        data.qpos[model.jnt_qposadr[joints]] = q
        mujoco.mj_kinematics(model, data)
        T = robot.fk(q)
        assert np.abs(data.site_xpos[site] - T[:3, 3]).max() < 1e-9
        assert np.abs(data.site_xmat[site].reshape(3, 3) - T[:3, :3]).max() < 1e-9


@pytest.mark.parametrize("name", vjsim.robot_names())
def test_model_holds_home_without_warnings_or_contacts(name):
    robot = vjsim.load_robot(name)
    model = mujoco.MjModel.from_xml_path(str(model_path(name)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    assert np.allclose(data.qpos, robot.home)
    mujoco.mj_forward(model, data)
    assert data.ncon == 0
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning)
    assert np.abs(data.qpos - robot.home).max() < 1e-3
