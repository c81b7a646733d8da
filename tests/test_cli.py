"""End-to-end tests of the command line, run as a real subprocess."""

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
