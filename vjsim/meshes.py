"""Collision meshes as MuJoCo can use them: convex, or split into convex parts.

MuJoCo collides a mesh by its convex hull. Most ROS-Industrial collision meshes are convex
already; a concave one (an upper arm with its motor housing beside the arm, a forearm fork) would
fill its hollows and report contacts that are not there. :func:`convex_parts` keeps a mesh whose
hull is within :data:`CONCAVITY` of its own volume, and splits any other with CoACD
(approximate convex decomposition, Wei et al., SIGGRAPH 2022). The parts are cached under
:func:`cache_dir`, keyed by the mesh file's bytes and the settings, so each mesh is split once per
machine (about 5–10 s each). Lengths [m].
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from .files import atomic_path

CONCAVITY = 1.1
"""Hull volume / mesh volume above which a mesh is split into convex parts."""
_COACD = {"threshold": 0.08, "mcts_iterations": 60, "mcts_max_depth": 2, "preprocess_resolution": 30, "resolution": 1000, "seed": 0}
_VERSION = "1"


def cache_dir() -> Path:
    """``$VJSIM_CACHE``, else ``$XDG_CACHE_HOME/vjsim``, else ``~/.cache/vjsim``."""
    if os.environ.get("VJSIM_CACHE"):
        return Path(os.environ["VJSIM_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vjsim"


def convex_parts(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces ``[(vertices (n, 3) [m], faces (m, 3) int)]`` of the mesh file at ``path``,
    in the mesh's own frame: the mesh itself when it is convex enough, else its CoACD parts."""
    import trimesh

    data = Path(path).read_bytes()
    key = hashlib.sha256(data + repr(sorted(_COACD.items())).encode() + _VERSION.encode()).hexdigest()[:20]
    cached = cache_dir() / "convex" / f"{key}.npz"
    if cached.is_file():
        with np.load(cached) as stored:
            count = int(stored["count"])
            return [(stored[f"v{i}"], stored[f"f{i}"]) for i in range(count)]
    mesh = trimesh.load(path, file_type=Path(path).suffix[1:], force="mesh")
    if mesh.convex_hull.volume <= CONCAVITY * abs(mesh.volume):
        parts = [(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32))]
    else:
        import coacd

        coacd.set_log_level("error")
        pieces = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **_COACD)
        parts = [(np.asarray(v, float), np.asarray(f, np.int32)) for v, f in pieces]
    arrays = {"count": np.array(len(parts))}
    for i, (v, f) in enumerate(parts):
        arrays[f"v{i}"], arrays[f"f{i}"] = v, f
    cached.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(cached) as tmp:
        np.savez_compressed(tmp, **arrays)
    return parts
