"""End-to-end tests of the command line, run as a real subprocess."""

import json
import subprocess
import sys


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vjsim", *args], capture_output=True, text=True, cwd=cwd)


def test_robots_lists_all_and_self_checks():
    result = run_cli("robots")
    assert result.returncode == 0, result.stderr
    for name in ("paper6r", "kr6r700sixx", "puma560", "irb2400"):
        assert f"{name}:" in result.stdout
    assert "6 of 6 robots passed the self-check" in result.stdout
    assert "FAILED" not in result.stdout


def test_unknown_robot_is_one_line_exit_2():
    result = run_cli("robots", "kr1000")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "kr1000" in lines[0] and "paper6r" in lines[0]
    assert "Traceback" not in result.stderr


SMALL_TASK = """name = "cli-box"
robot = "paper6r"
config = 0
[tool]
xyz = [150.0, 0.0, 100.0]
[box]
xyz = [250.0, -240.0, -250.0]
count = [4, 4]
pitch = [120.0, 120.0]
[lift]
height = 100.0
"""


def test_optimize_end_to_end(tmp_path):
    task = tmp_path / "cell.toml"
    task.write_text(SMALL_TASK)
    out = tmp_path / "out"
    result = run_cli("optimize", str(task), "--out", str(out))
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["orientation_field.png", "program.json", "reachability_after.png", "reachability_before.png", "workspace_map.png"]
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    data = json.loads((out / "program.json").read_text())
    assert data["summary"]["points"] == 16
    assert f"admissible after optimisation:            {data['summary']['admissible']} of 16" in result.stdout
    first = (out / "program.json").read_bytes()
    again = run_cli("optimize", str(task), "--out", str(out), "--no-plots")
    assert again.returncode == 0 and (out / "program.json").read_bytes() == first
    strict = run_cli("optimize", str(task), "--out", str(tmp_path / "strict"), "--no-plots", "--strict")
    assert strict.returncode == 1 and "--strict" in strict.stdout


def test_optimize_bad_task_writes_nothing(tmp_path):
    task = tmp_path / "cell.toml"
    task.write_text(SMALL_TASK.replace("count = [4, 4]", "count = [4, 0]"))
    out = tmp_path / "out"
    result = run_cli("optimize", str(task), "--out", str(out))
    assert result.returncode == 2
    assert result.stderr.strip() == f"vjsim optimize: error: {task}: box.count[1]: expected an integer 1..1000000, got 0"
    assert not out.exists()


def test_optimize_output_is_a_file(tmp_path):
    task = tmp_path / "cell.toml"
    task.write_text(SMALL_TASK)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = run_cli("optimize", str(task), "--out", str(blocker))
    assert result.returncode == 2 and "--out" in result.stderr and "not a directory" in result.stderr
