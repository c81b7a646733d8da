"""Validation reports: report.json (schema ``vjsim.report/2``) and JUnit XML for CI systems.

Per grid point: its status (passed, failed in the replay, or not admissible: the optimiser
rejected it and it was not replayed), its cycle time [s] and its motions (name, samples, start
and duration [s] in the point's cycle), and its failures (check, motion, step, time [s] in the
cycle, a sentence, the bodies). The summary counts points by status and failure records by check
apart, and gives the box's cycle time [s]: every replayed point's cycle end to end.

JUnit: a test case per grid point with its cycle time as ``time``; a not admissible point is
``<skipped>`` with the optimiser's reason; a failed one has one ``<failure>`` whose text lists
every failure; a cell that cannot work (``cell.failures``: the box in the pedestal, an obstacle
through standing tubes, another drop-off than the program's) is a test case of its own, and the
report's ``passed`` is false whatever its points.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from xml.etree import ElementTree as ET

from .checks import CHECKS
from .files import write_text
from .program import Program
from .replay import Replay

SCHEMA = "vjsim.report/2"
PASSED, FAILED, NOT_ADMISSIBLE = "passed", "failed", "not_admissible"
STATUSES = (PASSED, FAILED, NOT_ADMISSIBLE)


def _status(point) -> str:
    if point.passed:
        return PASSED
    return NOT_ADMISSIBLE if any(f.check == "not_admissible" for f in point.failures) else FAILED


def report_dict(program: Program, replay: Replay) -> dict:
    """The report as a JSON-ready dict; wall times stay out of it, so it is deterministic."""
    failures = Counter(f.check for p in [replay.cell, *replay.points] for f in p.failures)
    statuses = [_status(p) for p in replay.points]
    return {
        "schema": SCHEMA,
        "program": program.task.name,
        "robot": program.robot,
        "passed": replay.passed,
        "cell": {"task": replay.cell_source, "differs_from_program": replay.differences, "passed": replay.cell.passed, "failures": [f.to_dict() for f in replay.cell.failures]},
        "points": [
            {
                "index": list(p.index),
                "status": status,
                "passed": p.passed,
                "cycle_time": round(p.cycle_time, 6),
                "steps": p.steps,
                "motions": [m.to_dict() for m in p.motions],
                "failures": [f.to_dict() for f in p.failures],
            }
            for p, status in zip(replay.points, statuses)
        ],  # fmt: skip
        "summary": {
            "points": len(replay.points),
            "passed": statuses.count(PASSED),
            "failed": statuses.count(FAILED),
            "not_admissible": statuses.count(NOT_ADMISSIBLE),
            "cycle_time": round(sum(p.cycle_time for p in replay.points), 6),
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
    """One JUnit test case per grid point (``time``: its cycle time): a ``<skipped>`` for a point the
    optimiser rejected, one ``<failure>`` listing every failure of a point that failed."""
    summary = report["summary"]
    root = ET.Element("testsuites")
    cell_failed = bool(report["cell"]["failures"])
    suite = ET.SubElement(root, "testsuite", name=f"vjsim {report['program']}", tests=str(summary["points"] + cell_failed), failures=str(summary["failed"] + cell_failed),
                          errors="0", skipped=str(summary["not_admissible"]), time=f"{summary['cycle_time']:.3f}")  # fmt: skip
    cell = report["cell"]
    if cell["failures"]:  # the cell cannot work: a test case of its own, before the points
        case = ET.SubElement(suite, "testcase", classname=f"vjsim.{report['program']}", name="cell", time="0.000")
        failure = ET.SubElement(case, "failure", type=",".join(sorted({f["check"] for f in cell["failures"]})), message=f"the cell cannot work: {cell['failures'][0]['detail']}")
        failure.text = "\n".join(f"{f['check']}: {f['detail']}" for f in cell["failures"])
    for point in report["points"]:
        k, l = point["index"]
        case = ET.SubElement(suite, "testcase", classname=f"vjsim.{report['program']}", name=f"point ({k}, {l})", time=f"{point['cycle_time']:.3f}")
        failures = point["failures"]
        if point["status"] == NOT_ADMISSIBLE:
            ET.SubElement(case, "skipped", message=failures[0]["detail"])
        elif failures:
            first = failures[0]
            checks = sorted({f["check"] for f in failures})
            failure = ET.SubElement(case, "failure", type=",".join(checks), message=f"{len(failures)} failure{'s' * (len(failures) > 1)}: {first['check']} in {first['motion']} at step {first['step']}")
            failure.text = "\n".join(f"{f['check']} in {f['motion']} at step {f['step']}" + (f" ({f['time']:.3f} s)" if "time" in f else "") + f": {f['detail']}" for f in failures)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def point_statuses(report: dict) -> list[str]:
    """Per grid point of a report dict: passed, failed (validation) or not_admissible."""

    return [p["status"] for p in report["points"]]
