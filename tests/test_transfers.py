"""The cycle everywhere: refused without a drop-off, its transfers planned and proven, the fingers
kept off the walls and the tubes that stay, and every export carrying the report's motions."""

import dataclasses
import re

import numpy as np
import pytest
from cells import kr6_cell, paper_cell

from vjsim.app.cli import main
from vjsim.app.pipeline import keep_standing, optimize_task, plan_outcome
from vjsim.cell.replay import replay_program
from vjsim.cell.report import report_dict, write_report
from vjsim.model.robots import load_robot
from vjsim.model.task import parse_task_text
from vjsim.plan.lift import FingerGeometry, LiftGeometry
from vjsim.plan.optimize import GridSolution, optimize_grid
from vjsim.plan.program import NO_VIA, write_program

KR6 = load_robot("kr6r700sixx")
PAPER = load_robot("paper6r")
# a low wall between the paper box and its drop-off: the transfers go over it (taught via points) or round it (OMPL)
LOW_WALL = "[[scene.obstacle]]\nxyz = [450.0, 330.0, -150.0]\nsize = [400.0, 20.0, 120.0]\n"


def _planned(text: str, name: str = "cell.toml"):
    task = parse_task_text(text, name)
    robot = load_robot(task.robot)
    return plan_outcome(optimize_task(task, robot), robot)


def _failed(replay) -> list:
    """Every failure of the replay but the optimiser's rejections."""
    return [(p.index, f.check, f.motion, f.bodies) for p in replay.points for f in p.failures if f.check != "not_admissible"]


@pytest.fixture(scope="module")
def walled():
    """The paper cell behind a low wall, planned: its transfers need via points."""
    return _planned(paper_cell("walled", (2, 2), place=True) + LOW_WALL)


@pytest.fixture(scope="module")
def reracked():
    """The same cell re-racking into a 2 x 2 rack behind the wall, planned: 2 points admissible,
    their transfers over or round the wall through via points, each put into its slot."""
    return _planned(paper_cell("walled-rack", (2, 2)) + "[place]\nxyz = [300.0, 500.0, -200.0]\ncount = [2, 2]\npitch = [120.0, 120.0]\n" + LOW_WALL)


@pytest.mark.parametrize("command", ["validate", "run", "export"])
def test_the_cycle_commands_refuse_a_task_without_a_drop_off(tmp_path, command, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    task = tmp_path / "cell.toml"
    task.write_text(kr6_cell("no-place"))
    assert main(["optimize", str(task), "--out", str(tmp_path / "o"), "--no-plots"]) == 0  # the paper's problem: the lift alone
    target = str(task) if command == "run" else str(tmp_path / "o" / "program.json")
    args = [command, target] + (["--out", str(tmp_path / command)] if command != "validate" else ["--no-plots"])
    capsys.readouterr()
    assert main(args) == 2
    said = capsys.readouterr().err.strip()
    assert len(said.splitlines()) == 1 and ": place: no [place] table" in said and f"vjsim {command}" in said
    assert not (tmp_path / command).exists() and not (tmp_path / "o" / "report.json").exists()


def test_a_tube_the_lift_leaves_in_its_hole_is_refused():
    text = kr6_cell("short", (1, 1), place=True).replace("height = 100.0", "height = 80.5")  # tube 80 mm, clearance 1 mm
    with pytest.raises(Exception, match=r"lift\.height: 80\.5 mm does not lift the tube out of the box"):
        parse_task_text(text, "short.toml")
    parse_task_text(text.replace("height = 80.5", "height = 81.0"), "short.toml")  # its bottom clears the tops by the clearance


def test_a_wall_between_box_and_drop_off_gets_via_points_that_the_proof_passes(walled):
    """The direct PTPs drive the held tube or the arm through the wall (the replay of the program
    without its via points says where); the planner's via points — taught ones and OMPL's — pass."""
    program, stats = walled.program, walled.plan
    assert stats.taught >= 1 and stats.sampled >= 1 and stats.failed == 0 and stats.vias >= 2
    assert _failed(replay_program(program, PAPER)) == []
    direct = dataclasses.replace(program, points=[dataclasses.replace(p, via_approach=NO_VIA, via_place=NO_VIA) for p in program.points], via_retreat=NO_VIA)
    hits = _failed(replay_program(direct, PAPER))
    assert hits and all(check in ("collision", "clearance") and motion in ("approach", "place", "retreat") for _, check, motion, _ in hits)
    assert any("obstacle_0" in bodies for *_, bodies in hits)
    viaed = [p for p in program.points if len(p.via_approach) or len(p.via_place)]
    assert {p.index for p in viaed} <= {index for index, *_ in hits}  # via points only where a direct PTP fails


@pytest.mark.parametrize("case", ["obstacle at the drop-off", "obstacle on the lift"])
def test_a_point_no_path_saves_is_not_admissible_with_the_reason(case):
    """A point whose drop-off or lift hits an obstacle is not admissible, with the reason; its
    tube stays standing, and the rest of the program passes."""
    if case == "obstacle at the drop-off":  # where the gripper opens: no way to put the tube down
        text = kr6_cell("blocked", (1, 2), place=True) + "[[scene.obstacle]]\nxyz = [0.0, 450.0, 120.0]\nsize = [120.0, 120.0, 60.0]\n"
        reason = "its release fails the proof (obstacle_0 hits"
    else:
        text = kr6_cell("blocked", (1, 2), place=True) + "[[scene.obstacle]]\nxyz = [300.0, -60.0, 60.0]\nsize = [20.0, 20.0, 20.0]\n"  # across (0, 0)'s lift
        reason = "its descend fails the proof (obstacle_0 hits"
    outcome = _planned(text)
    first = outcome.program.points[0]
    assert not first.admissible and reason in first.reason(0.0), first.reason(0.0)
    replay = replay_program(outcome.program, KR6)
    assert _failed(replay) == [] and replay.points[0].failures[0].check == "not_admissible"
    if case == "obstacle on the lift":
        assert outcome.program.points[1].admissible and replay.points[1].passed


def test_a_wall_tight_box_keeps_the_fingers_off_its_walls():
    """Walls 11.5 mm from the outer tubes' axes and above the finger tips: an edge point's fingers
    must close along its wall (α fits), a corner's cannot (not admissible); the taught α = 0 drives
    the fingers of point (1, 0) to 0.5 mm from its wall, which the replay finds."""
    text = kr6_cell("tight", (3, 3), place=True) + "[scene]\nwall_margin = 11.5\nwall_height = 75.0\n"
    outcome = _planned(text)
    program = outcome.program
    by_index = {p.index: p for p in program.points}
    for corner in ((0, 0), (0, 2), (2, 0), (2, 2)):
        assert not by_index[corner].admissible and "fingers" in by_index[corner].reason(0.0)
    geometry = LiftGeometry.from_task(program.task)
    sweep = np.radians(np.arange(-180.0, 180.0, 5.0))
    for edge in ((0, 1), (2, 1), (1, 0), (1, 2)):
        point, i = by_index[edge], program.points.index(by_index[edge])
        assert point.admissible and point.finger >= 0.0
        at = geometry.finger_excess(np.full(len(sweep), i), sweep, sweep)
        assert (at < 0).any() and (at >= 0).any()  # only some α keep its fingers off its wall
    assert _failed(replay_program(program, KR6)) == []
    taught = dataclasses.replace(program, points=[_relift(program, i, 0.0) if p.index == (1, 0) else p for i, p in enumerate(program.points)])
    hits = {(index, motion, bodies) for index, check, motion, bodies in _failed(replay_program(taught, KR6)) if check in ("collision", "clearance")}
    assert any(index == (1, 0) and motion == "descend" and "box_wall_y0" in bodies and any(b.startswith("finger_") for b in bodies) for index, motion, bodies in hits), hits


def _relift(program, i: int, alpha: float):
    """Point ``i`` taught at ``alpha`` [rad] (its lift's joint values and poses for it), admissible: a hand-edited program."""
    from vjsim.plan.optimize import evaluate

    geometry = LiftGeometry.from_task(program.task)
    point, at = program.points[i], np.array([alpha])
    result = evaluate(KR6, geometry, np.array([i]), at, at, np.array([program.points[i].config]))
    poses = geometry.tcp_poses(np.array([i]), geometry.sample_alphas(at, at))[0]
    return dataclasses.replace(point, admissible=True, alpha=(alpha, alpha), q=result.q[0], poses=poses)


def test_the_tube_of_a_rejected_point_stays_standing_for_its_neighbours():
    """Point 0 rejected: its tube stands when point 1, 16 mm beside it along x, is unloaded; there
    the fingers closing along x would hit it (at 16 mm pitch they reach 11 mm out), so point 1 is
    optimised again to close along y."""
    task = parse_task_text(kr6_cell("pair", (2, 1), place=True).replace("pitch = [60.0, 60.0]", "pitch = [16.0, 60.0]"), "pair.toml")
    geometry = LiftGeometry.from_task(task)
    solution = optimize_grid(KR6, geometry, 0, task.lift_alpha)
    assert solution.result.admissible.all()
    rejected = solution.result._replace(admissible=np.array([False, True]))
    forced = GridSolution(solution.config, solution.alpha0, np.where([True, False], solution.alpha0, solution.alpha1), rejected)
    stays = FingerGeometry.from_task(task, np.array([True, False]))
    assert np.isfinite(stays.neighbours[1]).all() and (np.abs(stays.neighbours[1]) < 1.0).any()  # the stayed tube is point 1's neighbour
    assert (np.abs(geometry.fingers.neighbours[1]) >= 1.0).all()  # (without it, none: point 0 is earlier)
    kept, kept_geometry = keep_standing(task, KR6, geometry, forced)
    finger = kept_geometry.finger_excess(np.array([1]), kept.alpha0[1:], kept.alpha1[1:])[0]
    assert kept.result.admissible[1] and finger >= 0.0 and kept.result.finger[1] == pytest.approx(finger)
    sweep = np.radians(np.arange(0.0, 180.0, 5.0))
    assert (kept_geometry.finger_excess(np.ones(len(sweep), int), sweep, sweep) < 0).any()  # some α would hit it


# -- the exports carry the report's cycle ----------------------------------------------------


def _report_motions(report: dict) -> list[tuple[str, float]]:
    """The report's motions in order, each (name, duration [s]): the cycle the proof ran."""
    return [(m["name"], m["duration"]) for p in report["points"] for m in p["motions"]]


def _kind(name: str) -> str:
    return {"descend": "LIN", "lift": "LIN", "insert": "LIN", "withdraw": "LIN", "grip": "CLOSE", "release": "OPEN"}.get(name, "PTP")


# per format: where the cycle starts, and what a line is (the first rule that matches it): a motion
# (PTP, LIN), the gripper's output (CLOSE, OPEN), or a WAIT; ``t`` a duration [s] it states
GRAMMARS = {
    "krl": ("; ---- grid point", [(r"^PTP ", "PTP"), (r"^LIN ", "LIN"), (r"^\$OUT\[\d+\] = TRUE", "CLOSE"), (r"^\$OUT\[\d+\] = FALSE", "OPEN"),
                                  (r"^WAIT SEC (?P<t>[\d.]+)", "WAIT")]),
    "rapid": ("! grid point", [(r"^MoveAbsJ (?:.*\\T:=(?P<t>[\d.]+))?", "PTP"), (r"^MoveL ", "LIN"), (r"^SetDO \w+, 1;", "CLOSE"), (r"^SetDO \w+, 0;", "OPEN"),
                               (r"^WaitTime \\InPos, (?P<t>[\d.]+);", "WAIT")]),
    "tp": ("grid point", [(r":\s+J P\[", "PTP"), (r":\s+L P\[", "LIN"), (r"DO\[\d+\]=ON", "CLOSE"), (r"DO\[\d+\]=OFF", "OPEN"), (r"WAIT (?P<t>[\d.]+)\(sec\)", "WAIT")]),
}  # fmt: skip


def _parse(fmt: str, text: str) -> list[tuple[str, float | None]]:
    """The controller program's cycle as (kind, duration [s] or None), a WAIT's duration given to
    the output before it (before the first point: the gripper opened, home from wherever the robot stands)."""
    start, rules = GRAMMARS[fmt]
    out = []
    for line in text.split("/POS")[0].split(start, 1)[1].splitlines():
        for pattern, kind in rules:
            if m := re.search(pattern, line.strip()):
                seconds = float(m["t"]) if m.groupdict().get("t") else None
                if kind == "WAIT":
                    out[-1] = (out[-1][0], seconds)
                else:
                    out.append((kind, seconds))
                break
    return out


def _parse_csv(text: str) -> list[tuple[str, float]]:
    """The motions of the CSV's rows in order, each (name, duration): a motion's rows end at its end."""
    rows = [line.split(",") for line in text.splitlines() if not line.startswith("#")][1:]
    out, start, last, end = [], 0.0, None, "0"
    for k, l, motion, t, *_ in rows:
        if (motion, k, l) != last:
            if last is not None:
                out.append((last[0], float(end) - start))
                start = float(end)
            last = (motion, k, l)
        end = t
    out.append((last[0], float(end) - start))
    return [(re.sub(r"_via\d+$", "", name), d) for name, d in out]


@pytest.mark.parametrize(("cell", "fmt"), [(cell, fmt) for fmt in ("krl", "rapid", "tp", "csv") for cell in ("walled", "reracked") if cell == "walled" or fmt in ("rapid", "tp")])
def test_every_export_carries_the_motions_via_points_and_waits_of_the_report(tmp_path, request, cell, fmt):
    """Each format read back: the same motions as report.json, in its order — every via point a PTP
    of its own — with the report's waits (and, in RAPID, the PTPs' durations); the CSV's motions
    with the report's durations. The paper robot is generic: every format takes it. The walled
    drop-off in all four, the re-rack (its insert, release and withdraw at every slot) in RAPID and
    TP (tests/test_rerack.py reads KRL and CSV of the shipped re-rack task back)."""
    program = request.getfixturevalue(cell).program
    path = tmp_path / "program.json"
    write_program(program, path)
    report = report_dict(program, replay_program(program, PAPER))
    write_report(report, tmp_path / "report.json")
    assert main(["export", str(path), "--out", str(tmp_path / fmt), "--format", fmt]) == 0
    (exported,) = [f for f in (tmp_path / fmt).iterdir() if f.suffix != ".dat"]
    text = exported.read_text()
    expected = _report_motions(report)
    assert sum(name in ("approach", "place", "retreat") for name, _ in expected) > 2 * program.admissible + 1  # via points among them
    if fmt == "csv":
        got = _parse_csv(text)
        assert [n for n, _ in got] == [n for n, _ in expected]
        assert np.allclose([d for _, d in got], [d for _, d in expected], atol=2e-6)
        return
    got = _parse(fmt, text)
    assert [kind for kind, _ in got] == [_kind(name) for name, _ in expected]
    for (kind, seconds), (name, duration) in zip(got, expected):
        if kind in ("CLOSE", "OPEN") or (fmt == "rapid" and kind == "PTP"):
            assert seconds == pytest.approx(duration, abs=5e-4 if fmt == "tp" else 1e-6), name
    if fmt == "krl":  # the via points' joint values are the program's
        dat = (tmp_path / fmt / exported.with_suffix(".dat").name).read_text()
        vias = [v for p in program.points if p.admissible for v in (*p.via_approach, *p.via_place)] + list(program.via_retreat)
        written = [np.radians([float(x) for x in re.findall(r"A\d ([-\d.]+)", line)]) for line in dat.splitlines() if re.match(r"DECL E6AXIS (G\d+_\d+_(TOP|PLACE)\d+|RETREAT\d+)_AX", line)]
        assert len(written) == len(vias) and np.allclose(written, vias, atol=1e-8)


def test_the_planners_last_replay_is_the_validation_where_it_changed_nothing(walled):
    """A program whose direct PTPs all pass keeps the planner's replay as its proof: the report is
    the one a fresh replay gives, so `run` and the demo replay it once. Where the last round added
    via points (the walled cell) there is none: validate replays."""
    outcome = _planned(kr6_cell("direct", (2, 2), place=True))
    assert outcome.plan.proof is not None and outcome.plan.taught == outcome.plan.sampled == 0
    program = outcome.program
    assert report_dict(program, outcome.plan.proof) == report_dict(program, replay_program(program, KR6))
    assert walled.plan.proof is None and walled.plan.vias > 0
