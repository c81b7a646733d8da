"""KUKA KRL in: ``NAME.src`` with its ``NAME.dat`` read back into a :class:`~vjsim.plan.program.Program`.

The subset :mod:`vjsim.outputs.exporters.krl` writes, and hand edits within it: changed
coordinates, speeds and waits, inserted or deleted points, via points. The motion parameters
(``$VEL_AXIS``, ``$VEL.CP``, ``$ACC.CP``, ``$VEL.ORI1``, ``$ACC.ORI1``, the gripper's ``WAIT SEC``)
become the task's [motion] table; each grid point's block (its targets named ``G<k>_<l>_...``) its
lift: α0 and α1 from the orientation of its ``LIN`` targets (the TCP turned about the tool axis
from the box's down pose), its configuration from its lift-top ``E6AXIS``, the samples between
solved in that configuration, the poses along the file's own line from the pick to the top; the
``PTP`` targets before the top and after the lift are its via points. Every point in the file is
commanded, so every one is replayed: a target moved by hand fails the proof at its point (the
``program`` check: the file's poses are not the lift of its task and α), a point left out of the
file is not admissible. What the proof cannot hold the file to is refused, one line naming the
file, line and statement: an unknown statement, a frame other than the task's, a drop-off or rack
target other than the cycle's, grip or release waits that differ from point to point.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.geometry import abc_to_matrix, inverse, pose, wrap_angle
from ..model.robots import Robot
from ..model.task import Task
from ..plan.lift import LiftGeometry
from ..plan.optimize import GridSolution, evaluate
from ..plan.program import NO_VIA, Program, ProgramPoint, RackLift, build_program

ANGLE_TOLERANCE = 1e-6  # [rad] a LIN target's tool axis this far from the box normal is not the task's lift
JOINT_TOLERANCE = 1e-5  # [rad] an E6AXIS this far from the cycle's joint values is another target (the file holds 6 decimals of a degree)
POSITION_TOLERANCE = 1e-6  # [m] a rack target this far from its slot's lift is another place

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_STATEMENTS = [
    (re.compile(rf"^(PTP|LIN)\s+({_NAME})$", re.I), "move"),
    (re.compile(r"^\$OUT\[(\d+)\]\s*=\s*(TRUE|FALSE)$", re.I), "out"),
    (re.compile(r"^WAIT\s+SEC\s+([-+\d.eE]+)$", re.I), "wait"),
    (re.compile(r"^\$VEL_AXIS\[I\]\s*=\s*([-+\d.eE]+)$", re.I), "ptp_override"),
    (re.compile(r"^\$VEL\.CP\s*=\s*([-+\d.eE]+)$", re.I), "cp_speed"),
    (re.compile(r"^\$ACC\.CP\s*=\s*([-+\d.eE]+)$", re.I), "cp_acceleration"),
    (re.compile(r"^\$VEL\.ORI1\s*=\s*([-+\d.eE]+)$", re.I), "ori_speed"),
    (re.compile(r"^\$ACC\.ORI1\s*=\s*([-+\d.eE]+)$", re.I), "ori_acceleration"),
    (re.compile(r"^\$BASE\s*=\s*(\$NULLFRAME|BASE_BOX)$", re.I), "base"),
]
# what the exporter writes that changes nothing the proof runs
_IGNORED = re.compile(r"^(&ACCESS|&REL|DEF\s|END$|DECL\s+INT\s+I$|FOR\s+I\s*=|ENDFOR$|\$ACC_AXIS\[I\]|\$VEL\.ORI2|\$ACC\.ORI2|\$TOOL\s*=\s*TOOL_TCP$|"
                      r"\$ORI_TYPE\s*=\s*#VAR$|\$APO\.CDIS\s*=\s*0$)", re.I)  # fmt: skip


@dataclass
class _Block:
    """One grid point's statements: its PTP targets before the lift top, the lift top, its LIN
    targets (pick, top, and a rack's slot and over), the PTPs after the lift, and its waits."""

    index: tuple[int, int]
    line: int
    approach: list[np.ndarray] = field(default_factory=list)
    lins: list[np.ndarray] = field(default_factory=list)
    place: list[np.ndarray] = field(default_factory=list)
    waits: dict[str, float] = field(default_factory=dict)


def read_krl(src: Path, task: Task, robot: Robot) -> Program:
    """The program of ``src`` (a ``.src`` with its ``.dat`` beside it) in ``task``'s cell for its
    ``robot`` (the module docstring); InputError naming the file, line and statement."""
    dat = src.with_suffix(".dat")
    text, data = _read(src), _read(dat)
    decls = _declarations(data, str(dat))
    motion, base, blocks, retreat = task.motion, "$NULLFRAME", {}, []
    current: _Block | None = None
    gripper: str | None = None
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if not line or _IGNORED.match(line):
            continue
        kind, m = next(((k, p.match(line)) for p, k in _STATEMENTS if p.match(line)), (None, None))
        where = f"{src}:{n}: {line!r}"
        if kind is None:
            raise InputError(f"{where}: not a statement vjsim reads (the subset its export writes: PTP, LIN, $OUT, WAIT SEC and the motion parameters)")
        if kind == "base":
            base = m[1].upper()
        elif kind in ("ptp_override", "cp_speed", "cp_acceleration", "ori_speed", "ori_acceleration"):
            value = float(m[1])
            scale = {"ptp_override": 0.01, "ori_speed": np.pi / 180.0, "ori_acceleration": np.pi / 180.0}.get(kind, 1.0)
            motion = replace(motion, **{kind: value * scale})
        elif kind == "out":
            gripper = "grip" if m[2].upper() == "TRUE" else "release"
        elif kind == "wait":
            if current is None or gripper is None:
                raise InputError(f"{where}: a WAIT that follows no gripper output of a grid point")
            current.waits.setdefault(gripper, float(m[1]))
            if current.waits[gripper] != float(m[1]):
                raise InputError(f"{where}: a second {gripper} wait of another length at one grid point")
        else:
            move, name = m[1].upper(), m[2]
            target = decls.get(name.upper())
            if target is None:
                raise InputError(f"{where}: {name} is not declared in {dat.name}")
            grid = re.match(r"G(\d+)_(\d+)_", name, re.I)
            if grid:
                index = (int(grid[1]), int(grid[2]))
                if current is None or current.index != index:
                    if index in blocks:
                        raise InputError(f"{where}: grid point {index} appears twice")
                    current = blocks[index] = _Block(index, n)
                _add(current, move, target, where)
            elif name.upper() == "HOME_AX" or re.fullmatch(r"RETREAT\d+_AX", name, re.I):
                if name.upper() != "HOME_AX":
                    retreat.append(_joints(target, where))
                current = None
            else:
                raise InputError(f"{where}: {name} names no grid point (G<k>_<l>_...), via point of the retreat or HOME_AX")
    grip = {b.waits.get("grip") for b in blocks.values()} - {None}
    release = {b.waits.get("release") for b in blocks.values()} - {None}
    if len(grip) > 1 or len(release) > 1:
        raise InputError(f"{src}: WAIT SEC: the grip or release waits differ from point to point ({sorted(grip)}, {sorted(release)} s); the task's [motion] has one of each")
    motion = replace(motion, grip_time=grip.pop() if grip else motion.grip_time, release_time=release.pop() if release else motion.release_time)
    T_base_ref = task.T_base_box if base == "BASE_BOX" else np.eye(4)
    _check_frames(decls, task, base, str(dat))
    mine = replace(task, motion=motion)
    return _program(mine, robot, blocks, T_base_ref, retreat, str(src))


def _add(block: _Block, move: str, target: tuple[str, np.ndarray], where: str) -> None:
    kind, values = target
    if move == "PTP":
        if kind != "E6AXIS":
            raise InputError(f"{where}: a PTP to an {kind}: vjsim reads PTPs to E6AXIS targets (the exact configuration)")
        (block.place if block.lins else block.approach).append(values)
    else:
        if kind != "E6POS":
            raise InputError(f"{where}: a LIN to an {kind}: vjsim reads LINs to E6POS targets")
        block.lins.append(values)  # (how many a point has: _program's to check)


def _program(task: Task, robot: Robot, blocks: dict[tuple[int, int], _Block], T_base_ref: np.ndarray, retreat: list[np.ndarray], source: str) -> Program:
    """The program of the file's grid point blocks in ``task``'s cell."""
    geometry = LiftGeometry.from_task(task)
    count = task.count
    indices = {tuple(ix): i for i, ix in enumerate(task.grid_indices().tolist())}
    alpha0, alpha1, config = np.zeros(task.n_points), np.zeros(task.n_points), np.zeros(task.n_points, int)
    present, lines = np.zeros(task.n_points, bool), {}
    for index, block in blocks.items():
        where = f"{source}:{block.line}: grid point {index}"
        if index not in indices:
            raise InputError(f"{where}: outside the task's {count[0]} x {count[1]} box")
        if len(block.lins) != (4 if task.rack is not None else 2) or not block.approach:
            raise InputError(f"{where}: expected a PTP to its lift top, then LIN down and LIN up{' and the rack slot LINs' if task.rack else ''}")
        i = indices[index]
        pick, top = (T_base_ref @ _pose(v) for v in block.lins[:2])
        alpha0[i], alpha1[i] = (_alpha(geometry, T, where) for T in (pick, top))
        alpha1[i] = alpha0[i] + wrap_angle(alpha1[i] - alpha0[i])  # the controller turns the short way
        config[i] = int(robot.configuration(block.approach[-1]))
        present[i], lines[i] = True, (pick, top)
    result = evaluate(robot, geometry, np.arange(task.n_points), alpha0, alpha1, config)
    solution = GridSolution(config, alpha0, alpha1, result._replace(admissible=present))
    program = build_program(task, geometry, solution, solution, _racks(task, robot, blocks, indices, T_base_ref, source) if task.rack is not None else None)
    points = []
    for i, point in enumerate(program.points):
        block = blocks.get(point.index)
        if block is None:
            points.append(replace(point, admissible=False, transfer="not in the controller program"))
            continue
        where = f"{source}:{block.line}: grid point {point.index}"
        points.append(_point(point, block, lines[i], geometry, robot, where))
        _check_drop_off(task, robot, points[-1], block, where)
    return replace(program, points=points, admissible_before=0, via_retreat=np.array(retreat).reshape(-1, 6) if retreat else NO_VIA)


def _point(point: ProgramPoint, block: _Block, line: tuple[np.ndarray, np.ndarray], geometry: LiftGeometry, robot: Robot, where: str) -> ProgramPoint:
    """The program point of a grid point's block: the lift the file commands (its poses along the
    file's line from pick to top), its via points; refused where its lift top is another."""
    top = block.approach[-1]
    if np.abs(top - point.q[-1]).max() > JOINT_TOLERANCE:
        raise InputError(f"{where}: its lift top E6AXIS is {np.degrees(np.abs(top - point.q[-1]).max()):.4f} deg from the lift's own top in configuration "
                         f"{point.config} (another 2pi branch, or a hand edit the approach would carry into the lift)")  # fmt: skip
    pick, up = line
    poses = point.poses.copy()
    poses[:, :3, 3] = pick[:3, 3] + geometry.lam[:, None] * (up[:3, 3] - pick[:3, 3])
    vias = np.array(block.place[:-1]).reshape(-1, 6) if block.place else NO_VIA
    return replace(point, poses=poses, via_approach=np.array(block.approach[:-1]).reshape(-1, 6), via_place=vias)


def _racks(task: Task, robot: Robot, blocks: dict[tuple[int, int], _Block], indices: dict, T_base_ref: np.ndarray, source: str) -> list[RackLift | None]:
    """Each grid point's rack slot lift from its block's slot and over targets (α at both ends, the
    configuration of its place target), None for the points not in the file; refused where a
    target is not the task's slot."""
    rack = task.rack_task()
    geometry = LiftGeometry.from_task(rack)
    slots, alpha0, alpha1, config = [], [], [], []
    for index, block in blocks.items():
        i, where = indices[index], f"{source}:{block.line}: grid point {index}"
        slot, over = (T_base_ref @ _pose(v) for v in block.lins[2:])
        for T, lam in ((slot, 0.0), (over, 1.0)):
            expected = geometry.points[i] + lam * geometry.height * geometry.up
            if np.linalg.norm(T[:3, 3] - expected) > POSITION_TOLERANCE:
                raise InputError(f"{where}: its rack target is {np.linalg.norm(T[:3, 3] - expected) * 1e3:.3f} mm from slot {i}'s lift: the rack is the task's")
        a0, a1 = _alpha(geometry, slot, where), _alpha(geometry, over, where)
        slots.append(i)
        alpha0.append(a0)
        alpha1.append(a0 + wrap_angle(a1 - a0))
        config.append(int(robot.configuration(block.place[-1])) if block.place else 0)
    result = evaluate(robot, geometry, np.array(slots, dtype=int), np.array(alpha0), np.array(alpha1), np.array(config, dtype=int))  # (one call for all)
    out: list[RackLift | None] = [None] * task.n_points
    for k, i in enumerate(slots):
        out[i] = RackLift(config[k], (alpha0[k], alpha1[k]), result.q[k], True, float(result.margin[k]))
    return out


def _check_drop_off(task: Task, robot: Robot, point: ProgramPoint, block: _Block, where: str) -> None:
    """Refuse a place target other than the cycle's: the drop-off solved in the point's
    configuration from its lift top, or its rack slot's top."""
    if not block.place:
        raise InputError(f"{where}: no PTP to the drop-off after its lift")
    q = point.rack.q[-1] if point.rack is not None else robot.solve_near(task.T_base_place @ inverse(task.T_flange_tcp), point.config, point.q[-1])[0]
    error = np.abs(block.place[-1] - q).max()
    if error > JOINT_TOLERANCE:
        raise InputError(f"{where}: its drop-off E6AXIS is {np.degrees(error):.4f} deg from the cycle's (the task's [place]): the drop-off is the task's")


def _alpha(geometry: LiftGeometry, T: np.ndarray, where: str) -> float:
    """α [rad] of a LIN target's TCP pose ``T`` ``(4, 4)``: its rotation about the tool axis from the box's down pose."""
    R = geometry.R_down.T @ T[:3, :3]
    if abs(R[2, 2] - 1.0) > ANGLE_TOLERANCE**2 / 2:
        raise InputError(f"{where}: a LIN target whose tool axis is {np.degrees(np.arccos(np.clip(R[2, 2], -1, 1))):.4f} deg off the box normal: not a lift")
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _check_frames(decls: dict, task: Task, base: str, source: str) -> None:
    """Refuse a TOOL_TCP or BASE_BOX other than the task's: the proof would hold another cell."""
    for name, T, needed in (("TOOL_TCP", task.T_flange_tcp, True), ("BASE_BOX", task.T_base_box, base == "BASE_BOX")):
        if not needed:
            continue
        if name not in decls or decls[name][0] != "FRAME":
            raise InputError(f"{source}: {name}: not declared as a FRAME")
        error = np.abs(_pose(decls[name][1]) - T).max()
        if error > 1e-6:
            raise InputError(f"{source}: {name}: differs from the task's by up to {error * 1e3:.4f} mm (or 1e-3 of a rotation entry): it is another cell's")


def _declarations(text: str, source: str) -> dict[str, tuple[str, np.ndarray]]:
    """The .dat's ``DECL`` of E6AXIS (A1..A6 [rad]), E6POS and FRAME (X, Y, Z [m], A, B, C [rad]) by name (capitals)."""
    out = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if not line or re.match(r"^(&ACCESS|&REL|DEFDAT\s|ENDDAT$)", line, re.I):
            continue
        m = re.match(rf"^DECL\s+(E6AXIS|E6POS|FRAME)\s+({_NAME})\s*=\s*\{{(.*)\}}$", line, re.I)
        if m is None:
            raise InputError(f"{source}:{n}: {line!r}: not a declaration vjsim reads (DECL E6AXIS, E6POS or FRAME)")
        fields = {k.upper(): float(v) for k, v in re.findall(r"([A-Z]+\d?)\s+([-+\d.eE]+)", m[3], re.I)}
        kind = m[1].upper()
        keys = ["A1", "A2", "A3", "A4", "A5", "A6"] if kind == "E6AXIS" else ["X", "Y", "Z", "A", "B", "C"]
        if any(k not in fields for k in keys):
            raise InputError(f"{source}:{n}: {m[2]}: expected {', '.join(keys)}")
        values = np.array([fields[k] for k in keys])
        out[m[2].upper()] = (kind, np.radians(values) if kind == "E6AXIS" else np.concatenate([values[:3] * 1e-3, np.radians(values[3:])]))
    return out


def _pose(values: np.ndarray) -> np.ndarray:
    """T ``(4, 4)`` of KRL's X, Y, Z [m], A, B, C [rad] (R = Rz(A)·Ry(B)·Rx(C))."""
    return pose(abc_to_matrix(values[3:]), values[:3])


def _joints(target: tuple[str, np.ndarray], where: str) -> np.ndarray:
    kind, values = target
    if kind != "E6AXIS":
        raise InputError(f"{where}: a retreat via point must be an E6AXIS")
    return values


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", source=str(path)) from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot read: {error}", source=str(path)) from None
