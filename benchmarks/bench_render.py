"""Rendering speed of the full 25 × 25 paper scene at 640 × 480, per OpenGL backend.

Run: ``python benchmarks/bench_render.py [--timelapse]``. For EGL and OSMesa (each in a child
process, since MUJOCO_GL is fixed at import) it prints frames per second of vjsim's film settings
and of MuJoCo's defaults (shadows, 4× multisampling, fine tessellation) on the same frames, and
with ``--timelapse`` the wall time of the whole-box time-lapse video (``vjsim render`` defaults).
Goals: ≥ 10 frames/s; the whole box in ≤ 2 minutes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path


def measure(timelapse: bool, frames: int = 120) -> None:
    import mujoco
    import numpy as np

    from vjsim.pipeline import optimize_task
    from vjsim.render import Film, RenderOptions, render_video
    from vjsim.robots import load_robot
    from vjsim.scene import build_cell
    from vjsim.task import builtin_task_path, load_task

    task = load_task(builtin_task_path("paper_box"))
    robot = load_robot(task.robot)
    program = optimize_task(task, robot).program
    statuses = ["passed" if p.admissible else "not_admissible" for p in program.points]
    q = np.linspace(program.points[0].q[0], program.points[-1].q[-1], frames)
    results = {}
    film = Film(build_cell(task, robot, visuals=True), statuses, RenderOptions(quiet=True))
    start = time.perf_counter()
    for qi in q:
        film.frame(qi, None, [("benchmark", (255, 255, 255))])
    results["vjsim settings"] = frames / (time.perf_counter() - start)
    # baseline: the same cell, camera and frames with MuJoCo's default render settings
    cell = build_cell(task, robot, visuals=True)
    cell.model.vis.global_.offwidth, cell.model.vis.global_.offheight = 640, 480
    renderer, data = mujoco.Renderer(cell.model, 480, 640), mujoco.MjData(cell.model)
    start = time.perf_counter()
    for qi in q:
        data.qpos[cell.qpos_adr] = qi
        mujoco.mj_kinematics(cell.model, data)
        mujoco.mj_camlight(cell.model, data)
        renderer.update_scene(data, film.camera)
        renderer.render()
    results["MuJoCo defaults"] = frames / (time.perf_counter() - start)
    renderer.close()
    film.close()
    backend = os.environ["MUJOCO_GL"]
    tuned, naive = results["vjsim settings"], results["MuJoCo defaults"]
    print(f"{backend}: {tuned:.1f} frames/s with vjsim's settings, {naive:.1f} frames/s with MuJoCo's defaults (x{tuned / naive:.1f})")
    if timelapse:
        out = Path(f"/tmp/vjsim-bench-{backend}.mp4")
        stats = render_video(program, robot, statuses, out, RenderOptions(quiet=True))
        print(f"{backend}: whole-box time-lapse, {stats.frames} frames in {stats.seconds:.1f} s ({stats.fps:.1f} frames/s incl. encoding)")
        out.unlink()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timelapse", action="store_true")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        measure(args.timelapse)
        return
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend)
        env.pop("PYOPENGL_PLATFORM", None)
        cmd = [sys.executable, __file__, "--child"] + (["--timelapse"] if args.timelapse else [])
        subprocess.run(cmd, env=env, check=True)


if __name__ == "__main__":
    main()
