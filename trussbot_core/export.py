"""Export a truss state: JSON (topology + vertices) and triangle meshes (.stl, .ply, .glb).

JSON layout (SI units, 0-based indices)::

    {
      "format": "trussbot-truss", "version": 1, "name": ..., "units": "m",
      "side": s, "modules": N,
      "vertices": [[x, y, z], ...],          # 4N rows; module i's corners at rows 4i..4i+3
      "connections": [[i, a, j, b], ...],    # corner a of module i joined to corner b of module j
      "tendons": [{"name", "a": [module, corner], "b": [...], "length", "min_length", "max_length"}],
      "module_mass": [kg, ...]
    }

Meshes hold one closed tetrahedron per module (4 vertices, 4 outward faces; joined corners stay
separate vertices), merged into one mesh; tendons are not meshed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .topology import Truss

#: Output formats by file extension.
MESH_FORMATS = (".stl", ".ply", ".glb")
FORMATS = (".json", *MESH_FORMATS)

#: Faces of a tetrahedron (corner triples), each wound counter-clockwise seen from outside when
#: corners 0, 1, 2, 3 are positively oriented (det[p1 − p0, p2 − p0, p3 − p0] > 0).
_TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)


class ExportError(ValueError):
    """The output file cannot be produced (unknown extension, wrong array shape)."""


def output_format(path: str | Path) -> str:
    """Lower-case extension of ``path`` if it is one of :data:`FORMATS`, else ExportError."""
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        raise ExportError(f"{path}: unknown output extension {ext or '(none)'!r}; allowed: {', '.join(FORMATS)}")
    return ext


def _check_vertices(truss: Truss, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (truss.n_vertices, 3):
        raise ExportError(f"vertices must have shape ({truss.n_vertices}, 3), got {q.shape}")
    return q


def truss_to_dict(truss: Truss, q: np.ndarray) -> dict[str, Any]:
    """The JSON-ready description of ``truss`` at vertices ``q`` (4N, 3), m."""
    q = _check_vertices(truss, q)
    tendons = [
        {
            "name": t.name,
            "a": [int(t.a[0]), int(t.a[1])],
            "b": [int(t.b[0]), int(t.b[1])],
            "length": float(t.length),
            "min_length": float(t.min_length),
            "max_length": float(t.max_length),
        }
        for t in truss.tendons
    ]
    mass = np.asarray(truss.module_mass, dtype=float)
    return {
        "format": "trussbot-truss",
        "version": 1,
        "name": truss.name,
        "units": "m",
        "side": float(truss.side),
        "modules": int(truss.n_modules),
        "vertices": q.tolist(),
        "connections": np.asarray(truss.connections, dtype=np.int64).reshape(-1, 4).tolist(),
        "tendons": tendons,
        "module_mass": mass.tolist() if mass.size == truss.n_modules else [],
    }


def write_json(truss: Truss, q: np.ndarray, path: str | Path) -> None:
    """Write :func:`truss_to_dict` to ``path``."""
    Path(path).write_text(json.dumps(truss_to_dict(truss, q), indent=1) + "\n")


def module_faces(q: np.ndarray) -> np.ndarray:
    """(4N, 3) vertex indices of the outward-wound faces of every module of ``q`` (4N, 3)."""
    q = np.asarray(q, dtype=float)
    n = len(q) // 4
    m = q.reshape(n, 4, 3)
    det = np.linalg.det(m[:, 1:] - m[:, :1])
    faces = np.broadcast_to(_TET_FACES, (n, 4, 3)).copy()
    flip = det < 0
    faces[flip] = faces[flip][:, :, [0, 2, 1]]
    return np.asarray((faces + 4 * np.arange(n)[:, None, None]).reshape(-1, 3))


def truss_mesh(truss: Truss, q: np.ndarray) -> Any:
    """One ``trimesh.Trimesh`` of all module tetrahedra (4N vertices, 4N faces)."""
    import trimesh

    q = _check_vertices(truss, q)
    return trimesh.Trimesh(vertices=q, faces=module_faces(q), process=False)


def write_mesh(truss: Truss, q: np.ndarray, path: str | Path) -> None:
    """Write the module mesh to ``path`` (.stl, .ply or .glb, by extension)."""
    ext = output_format(path)
    if ext not in MESH_FORMATS:
        raise ExportError(f"{path}: not a mesh extension; allowed: {', '.join(MESH_FORMATS)}")
    truss_mesh(truss, q).export(str(path), file_type=ext[1:])


def export(truss: Truss, q: np.ndarray, path: str | Path) -> str:
    """Write ``truss`` at ``q`` to ``path`` in the format its extension names; returns the format."""
    ext = output_format(path)
    if ext == ".json":
        write_json(truss, q, path)
    else:
        write_mesh(truss, q, path)
    return ext
