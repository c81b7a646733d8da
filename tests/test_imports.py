"""KRL in: an exported program read back is the same program with the same verdict; a hand edit
fails the proof at the point edited, or is refused with one line naming the file and line."""

import re

import numpy as np
import pytest
from cells import kr6_cell

from vjsim.app.cli import main
from vjsim.app.pipeline import optimize_task, plan_outcome
from vjsim.cell.replay import replay_program
from vjsim.cell.report import report_dict, write_report
from vjsim.errors import InputError
from vjsim.imports.krl import read_krl
from vjsim.model.robots import load_robot
from vjsim.model.task import builtin_task_path, load_task, parse_task_text
from vjsim.plan.program import write_program

KR6 = load_robot("kr6r700sixx")


def _exported(tmp_path, program, base="robot"):
    """``program`` validated and exported as KRL into ``tmp_path/base``: the .src path."""
    folder = tmp_path / base
    folder.mkdir()
    write_program(program, folder / "program.json")
    write_report(report_dict(program, replay_program(program, KR6)), folder / "report.json")
    assert main(["export", str(folder / "program.json"), "--out", str(folder), "--base", base, "--name", "cell"]) == 0
    return folder / "cell.src"


@pytest.fixture(scope="module")
def cell_task(tmp_path_factory):
    """A 2 x 3 KR 6 cell with a drop-off, its task file and its planned program."""
    text = kr6_cell("import", (2, 3), place=True).replace('robot = "kr6r700sixx"', 'robot = "kr6r700sixx"\nconfig = 0')
    path = tmp_path_factory.mktemp("task") / "cell.toml"
    path.write_text(text)
    task = parse_task_text(text, str(path))
    return path, plan_outcome(optimize_task(task, KR6), KR6).program


@pytest.mark.parametrize("base", ["robot", "box"])
def test_an_exported_program_reads_back_as_itself(tmp_path, cell_task, base):
    path, program = cell_task
    back = read_krl(_exported(tmp_path, program, base), program.task, KR6)
    assert back.task.motion == program.task.motion and back.admissible == program.admissible
    for a, b in zip(program.points, back.points):
        assert np.abs(np.subtract(a.alpha, b.alpha)).max() < 1e-7 and a.config == b.config
        assert np.abs(a.q - b.q).max() < 1e-7 and np.abs(a.poses[:, :3, 3] - b.poses[:, :3, 3]).max() < 1e-9  # (the file: 1e-6 mm, 1e-6 deg)
        assert np.abs(a.poses[:, :3, :3] - b.poses[:, :3, :3]).max() < 1e-7
    mine, theirs = replay_program(program, KR6), replay_program(back, KR6)
    assert mine.passed and theirs.passed
    assert [r.cycle_time for r in theirs.points] == pytest.approx([r.cycle_time for r in mine.points], abs=1e-6)


def test_the_rerack_program_reads_back_as_itself(tmp_path, shipped):
    program = shipped("kr6_rerack")
    task = load_task(builtin_task_path("kr6_rerack"))
    back = read_krl(_exported(tmp_path, program), task, KR6)
    for a, b in zip(program.points, back.points):
        assert np.abs(np.subtract(a.rack.alpha, b.rack.alpha)).max() < 1e-7 and np.abs(a.rack.q - b.rack.q).max() < 1e-7
    assert replay_program(back, KR6).passed


def _edit(src, pattern, replacement, suffix=".dat"):
    path = src.with_suffix(suffix)
    text = path.read_text()
    assert re.search(pattern, text), pattern
    path.write_bytes(re.sub(pattern, replacement, text, count=1).encode())


def test_a_target_moved_by_hand_fails_at_its_point(tmp_path, cell_task, capsys):
    """G0_1_PICK moved 5 mm in X: `vjsim import` then `vjsim validate` fails grid point (0, 1) alone,
    check `program` in its lift, 5.000 mm from the lift of its task."""
    path, program = cell_task
    src = _exported(tmp_path, program)
    _edit(src, r"(DECL E6POS G0_1_PICK = \{X )([-\d.]+)", lambda m: m[1] + f"{float(m[2]) + 5.0:.6f}")
    assert main(["import", str(src), "--task", str(path), "--out", str(tmp_path / "in")]) == 0
    assert main(["validate", str(tmp_path / "in" / "program.json")]) == 1
    import json

    report = json.loads((tmp_path / "in" / "report.json").read_text())
    failed = [(p["index"], f["check"], f["motion"]) for p in report["points"] for f in p["failures"]]
    assert failed == [([0, 1], "program", "lift")]
    assert "5.000 mm" in report["points"][1]["failures"][0]["detail"]


def test_a_deleted_point_is_left_out_and_the_speed_is_the_files(tmp_path, cell_task):
    """Grid point (1, 2)'s block deleted and $VEL.CP halved: the point is not admissible ("not in
    the controller program"), the rest pass at the file's speed (each LIN takes longer)."""
    _, program = cell_task
    src = _exported(tmp_path, program)
    text = src.read_text()
    text = re.sub(r"; ---- grid point \(1, 2\).*?(?=PTP HOME_AX)", "", text, flags=re.S)
    src.write_bytes(text.replace("$VEL.CP = 0.2500", "$VEL.CP = 0.1250").encode())
    back = read_krl(src, program.task, KR6)
    assert back.task.motion.cp_speed == 0.125 and not back.points[5].admissible and back.points[5].transfer == "not in the controller program"
    replay, before = replay_program(back, KR6), replay_program(program, KR6)
    assert [r.passed for r in replay.points[:5]] == [True] * 5
    descend = [next(m.duration for m in r.motions if m.name == "descend") for r in (replay.points[0], before.points[0])]
    assert descend[0] > descend[1]


@pytest.mark.parametrize(("edit", "message"), [
    ((r"WAIT SEC 0.3", "WAIT SEC 0.5", ".src"), r"WAIT SEC: the grip or release waits differ from point to point"),
    ((r"LIN G0_1_TOP", "CIRC G0_1_TOP, G0_1_PICK", ".src"), r"cell.src:\d+: 'CIRC G0_1_TOP, G0_1_PICK': not a statement vjsim reads"),
    ((r"\$BASE = \$NULLFRAME", "$BASE = BASE_BOX", ".src"), r"cell.dat: BASE_BOX: not declared as a FRAME"),
    ((r"(DECL E6AXIS G0_0_PLACE_AX = \{A1 )([-\d.]+)", lambda m: m[1] + f"{float(m[2]) + 1.0:.6f}", ".dat"), r"grid point \(0, 0\): its drop-off E6AXIS is 1.0000 deg from the cycle's"),
    ((r"(DECL E6AXIS G0_0_TOP_AX = \{A1 )([-\d.]+)", lambda m: m[1] + f"{float(m[2]) + 1.0:.6f}", ".dat"), r"grid point \(0, 0\): its lift top E6AXIS is 1.0000 deg from the lift's own top"),
])  # fmt: skip
def test_what_the_proof_cannot_hold_the_file_to_is_refused(tmp_path, cell_task, edit, message):
    _, program = cell_task
    src = _exported(tmp_path, program)
    _edit(src, edit[0], edit[1], edit[2])
    with pytest.raises(InputError, match=message):
        read_krl(src, program.task, KR6)
