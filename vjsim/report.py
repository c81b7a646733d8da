"""Validation reports: report.json (schema ``vjsim.report/1``) and JUnit XML for CI systems."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from xml.etree import ElementTree as ET

from .checks import CHECKS
from .files import write_text
from .program import Program
from .replay import Replay

SCHEMA = "vjsim.report/1"
PASSED, FAILED, NOT_ADMISSIBLE = "passed", "failed", "not_admissible"


def report_dict(program: Program, replay: Replay) -> dict:
    """The report as a JSON-ready dict; timings stay out of it, so it is deterministic."""
    failures = Counter(f.check for p in replay.points for f in p.failures)
    return {
        "schema": SCHEMA,
        "program": program.task.name,
        "robot": program.robot,
        "passed": replay.passed,
        "cell": {"task": replay.cell_source, "differs_from_program": replay.differences},
        "points": [{"index": list(p.index), "passed": p.passed, "steps": p.steps, "motions": [m.to_dict() for m in p.motions], "failures": [f.to_dict() for f in p.failures]} for p in replay.points],
        "summary": {
            "points": len(replay.points),
            "passed": sum(p.passed for p in replay.points),
            "failed": sum(not p.passed for p in replay.points),
            "steps": replay.steps,
            "step_mm": replay.step * 1e3,
            "clearance_mm": replay.clearance * 1e3,
            "max_step_mm": max((m.max_step * 1e3 for p in replay.points for m in p.motions), default=0.0),
            "failures": {check: failures.get(check, 0) for check in CHECKS},
        },
    }


def write_report(report: dict, path: Path) -> None:
    write_text(path, json.dumps(report, indent=1) + "\n")


def junit_xml(report: dict) -> str:
    """One JUnit test case per grid point, a <failure> per failed check."""
    summary = report["summary"]
    root = ET.Element("testsuites")
    suite = ET.SubElement(root, "testsuite", name=f"vjsim {report['program']}", tests=str(summary["points"]), failures=str(summary["failed"]), errors="0")
    for point in report["points"]:
        k, l = point["index"]
        case = ET.SubElement(suite, "testcase", classname=f"vjsim.{report['program']}", name=f"point ({k}, {l})")
        for f in point["failures"]:
            failure = ET.SubElement(case, "failure", type=f["check"], message=f"{f['check']} in {f['motion']} at step {f['step']}")
            failure.text = f["detail"]
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def point_statuses(report: dict) -> list[str]:
    """Per grid point of a report dict: passed, failed (validation) or not_admissible."""

    def status(point: dict) -> str:
        if point.get("passed"):
            return PASSED
        checks = {f.get("check") for f in point.get("failures", [])}
        return NOT_ADMISSIBLE if "not_admissible" in checks else FAILED

    return [status(p) for p in report["points"]]
