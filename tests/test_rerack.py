"""Re-racking: [place] as a second grid. The optimiser solves α at both ends of every transfer,
the proof and the films keep the placed tubes standing in the rack, and the exports carry the
same cycle as the report."""

import csv
import dataclasses
import json
import re

import numpy as np
import pytest

from vjsim.app.cli import main
from vjsim.cell.replay import replay_program
from vjsim.cell.report import report_dict, write_report
from vjsim.cell.scene import build_cell
from vjsim.cell.statics import static_overlaps
from vjsim.errors import InputError
from vjsim.model.robots import load_robot
from vjsim.model.task import Obstacle, builtin_task_path, parse_task_text
from vjsim.plan.lift import FingerGeometry, LiftGeometry
from vjsim.plan.optimize import optimize_grid
from vjsim.plan.program import RackLift, build_program, program_json, read_program, write_program

CYCLE = ["approach", "descend", "grip", "lift", "place", "insert", "release", "withdraw"]


@pytest.fixture(scope="module")
def rerack(shipped):
    """The shipped re-rack task's program (optimised, its transfers planned) and its replay."""
    program = shipped("kr6_rerack")
    return program, replay_program(program, load_robot(program.robot))


def test_the_shipped_rerack_task_is_optimised_at_both_ends_and_proven(rerack):
    program, replay = rerack
    assert program.admissible == program.task.n_points == 24
    assert all(p.rack is not None and p.rack.admissible for p in program.points)
    # α at the slots is the rack's own optimisation, not the pick's
    assert any(abs(p.rack.alpha[0] - p.alpha[0]) > 1e-3 for p in program.points)
    assert replay.passed, [f for r in replay.points for f in r.failures][:3]
    for n, report in enumerate(replay.points):
        assert [m.name for m in report.motions] == CYCLE + ["retreat"] * (n == len(replay.points) - 1)
        insert = next(m for m in report.motions if m.name == "insert")
        assert insert.duration > 0.0


def test_the_rack_lift_reaches_its_slot(rerack):
    """The tube stands in slot n at the end of grid point n's insert: the TCP there is the slot's
    grid point of the rack, at the slot's α (the rack's lift, run backwards)."""
    program, _ = rerack
    robot = load_robot(program.robot)
    rack = LiftGeometry.from_task(program.task.rack_task())
    for n, point in enumerate(program.points):
        T = robot.fk(point.rack.q[0]) @ program.task.T_flange_tcp
        expected = rack.tcp_poses(np.array(n), np.array([point.rack.alpha[0]]), np.zeros(1))[0]
        assert np.abs(T - expected).max() < 1e-9


def test_program_json_round_trips_the_rack_lifts(tmp_path, rerack):
    program, _ = rerack
    write_program(program, tmp_path / "program.json")
    back = read_program(tmp_path / "program.json")
    assert program_json(back) == program_json(program)
    data = json.loads((tmp_path / "program.json").read_text())
    del data["points"][3]["rack"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"points\[3\]\.rack"):
        read_program(tmp_path / "bad.json")


def test_placed_tubes_stand_for_every_later_motion(rerack):
    """Fault: the rack's α optimised as if the rack stayed empty, at a pitch where the open
    fingers come up against the tubes placed before. The proof names the first such point's
    withdraw or insert and the placed tube; the real program (optimised around them) passes."""
    program, _ = rerack
    task = dataclasses.replace(program.task, rack=dataclasses.replace(program.task.rack, pitch=(0.0135, 0.0135)))
    robot = load_robot(task.robot)
    rack = task.rack_task()
    geometry = dataclasses.replace(LiftGeometry.from_task(rack), fingers=FingerGeometry.from_task(rack, filled=np.zeros(rack.n_points, bool)))
    blind = optimize_grid(robot, geometry, task.config, task.lift_alpha)
    slots = build_program(rack, geometry, blind, blind).points
    points = [dataclasses.replace(p, rack=RackLift(s.config, s.alpha, s.q, True, s.margin)) for p, s in zip(program.points, slots)]
    faulty = dataclasses.replace(program, task=task, points=points)
    replay = replay_program(faulty, robot)
    failed = [(i, f) for i, r in enumerate(replay.points) for f in r.failures]
    assert failed, "fingers among placed tubes went unnoticed"
    first, failure = failed[0]
    assert failure.motion in ("insert", "release", "withdraw")
    assert any(name.startswith("rack_tube_") for name in failure.bodies)
    k, l = (int(x) for x in re.findall(r"rack_tube_(\d+)_(\d+)", " ".join(failure.bodies))[0])
    assert k * rack.count[1] + l < first  # a tube placed before, standing
    assert 0.0 < failure.time <= replay.points[first].cycle_time
    from dense import dense_failures  # the independent reference finds that pair too

    assert frozenset(failure.bodies) in dense_failures(faulty, robot, [first])[first]


def test_an_obstacle_through_the_rack_fails_the_cell(rerack):
    program, _ = rerack
    task = program.task
    slot = np.array([task.place_xyz[0] + 0.02, task.place_xyz[1] + 0.04, task.place_xyz[2] - 0.04])
    blocked = dataclasses.replace(task, scene=dataclasses.replace(task.scene, obstacles=(Obstacle(tuple(slot), (0.0, 0.0, 0.0), (0.004, 0.004, 0.2)),)))
    cell = build_cell(blocked, load_robot(task.robot), visuals=False)
    overlaps = static_overlaps(cell)
    assert any(a.startswith("rack_tube_1_2") and b == "obstacle_0" for a, b, _ in overlaps), overlaps


def _rack(text: str, **keys: str) -> str:
    """The re-rack task's text with its [place] table's ``keys`` (TOML values) set."""
    box, place = text.rsplit("[place]", 1)
    for key, value in keys.items():
        place = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", place) if re.search(rf"(?m)^{key} = ", place) else place + f"{key} = {value}\n"
    return box + "[place]" + place


def test_task_rack_table(tmp_path):
    text = builtin_task_path("kr6_rerack").read_text()
    task = parse_task_text(text, "rerack.toml")
    assert task.rack.count == (4, 6) and task.rack.pitch == pytest.approx((0.02, 0.02))
    assert task.rack_task().T_base_box == pytest.approx(task.T_base_place)
    assert parse_task_text(_rack(text), "same.toml") == dataclasses.replace(task, source="same.toml")
    with pytest.raises(InputError, match=r"rerack.toml: place.count: the rack has 4 x 5 slots, fewer than the box's 4 x 6 tubes"):
        parse_task_text(_rack(text, count="[4, 5]"), "rerack.toml")
    with pytest.raises(InputError, match=r"place.pitch: 10 mm: tubes of radius 6 mm overlap"):
        parse_task_text(_rack(text, pitch="[10.0, 20.0]"), "rerack.toml")
    path = tmp_path / "bad.toml"
    path.write_text(_rack(text, slots="3"))
    assert main(["optimize", str(path), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_exports_carry_the_cycle_the_report_proved(tmp_path, rerack):
    """KRL and CSV read back: per point the report's motions in its order, the gripper's waits
    the report's grip and release durations, and the CSV's samples at the report's times."""
    program, replay = rerack
    write_program(program, tmp_path / "program.json")
    write_report(report_dict(program, replay), tmp_path / "report.json")
    assert main(["export", str(tmp_path / "program.json"), "--out", str(tmp_path / "krl")]) == 0
    assert main(["export", str(tmp_path / "program.json"), "--format", "csv", "--out", str(tmp_path / "csv")]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    src = (tmp_path / "krl" / "kr6_rerack.src").read_text()
    blocks = re.split(r"; ---- grid point \((\d+), (\d+)\)[^\n]*\n", src.split("PTP HOME_AX", 1)[1])[1:]
    statement = {"approach": "PTP", "descend": "LIN", "grip": "$OUT[1] = TRUE", "lift": "LIN", "place": "PTP", "insert": "LIN", "release": "$OUT[1] = FALSE", "withdraw": "LIN"}
    rows = list(csv.DictReader(line for line in (tmp_path / "csv" / "kr6_rerack.csv").read_text().splitlines() if not line.startswith("#")))
    assert len(blocks) == 3 * len(report["points"])
    for (k, l, body), point in zip(zip(blocks[0::3], blocks[1::3], blocks[2::3]), report["points"]):
        assert [int(k), int(l)] == point["index"]
        motions = [m for m in point["motions"] if m["name"] != "retreat"]
        lines = [line for line in body.splitlines() if line and not line.startswith(";") and not line.startswith("PTP HOME_AX")]
        done = [line if line.startswith("$OUT") else line.split()[0] for line in lines if not line.startswith("WAIT") and line not in ("END",)]
        assert done == [statement[m["name"]] for m in motions]
        waits = [float(line.split()[2]) for line in lines if line.startswith("WAIT")]
        assert waits == pytest.approx([m["duration"] for m in motions if m["name"] in ("grip", "release")])
        mine = [r for r in rows if (int(r["k"]), int(r["l"])) == tuple(point["index"])]
        assert list(dict.fromkeys(r["motion"] for r in mine)) == list(dict.fromkeys(m["name"] for m in point["motions"]))
        starts = {r["motion"]: float(r["t_s"]) for r in reversed(mine)}  # each motion's first sample
        ends = {r["motion"]: float(r["t_s"]) for r in mine}
        for m in motions:
            assert ends[m["name"]] - starts[m["name"]] <= m["duration"] + 1e-6
        holding = {r["motion"]: r["holding"] for r in mine}
        assert holding["insert"] in ("1", "True", "true") and holding["withdraw"] in ("0", "False", "false")


def test_the_film_fills_the_rack(rerack, egl):
    """The tubes placed are drawn in their slots from their withdraw on, in every later frame."""
    from vjsim.outputs.exporters.sequence import build_sequence
    from vjsim.outputs.render import Film, RenderOptions, film_cell, plan_shots

    program, _ = rerack
    robot = load_robot(program.robot)
    cell = film_cell(program.task, robot, ["passed"] * program.task.n_points)
    options = RenderOptions(points=(0, 1, 2))
    shots = plan_shots(build_sequence(program, robot, progress=False), cell, options)
    placed = [s.placed for s in shots if s.point == 1]
    assert not placed[0] and placed[-1]
    film = Film(cell, options)
    try:
        drawn, model = cell.drawn_rack, cell.model
        hidden = [np.ptp(model.mesh_vert[drawn.vertices[drawn.start[i] : drawn.start[i + 1]]], axis=0).max() == 0.0 for i in range(3)]
        assert all(hidden)
        film.show_placed(1, True)
        v = model.mesh_vert[drawn.vertices[drawn.start[1] : drawn.start[2]]]
        assert np.ptp(v, axis=0).max() > 0.01
    finally:
        film.close()
