"""Meshes as LIGGGHTS reads them: ASCII STL files, and the digest of a set of meshes that goes
into a run's identity.  Each rig builds its own geometry (``calib.rigs.<rig>.geometry``); the
cylinders several rigs use (a cup, an open tube, a disk) are here."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import trimesh


def mesh_digest(meshes) -> str:
    """Hash of the ASCII STL text of each mesh (what LIGGGHTS reads): part of a run's spec, so that
    a change in how calib builds its geometry never reuses results of the old meshes."""
    h = hashlib.sha256()
    for mesh in meshes:
        h.update(trimesh.exchange.stl.export_stl_ascii(mesh).encode())
    return h.hexdigest()[:16]


def write_stl(mesh: trimesh.Trimesh, path: Path) -> Path:
    """ASCII STL (LIGGGHTS reads ASCII STL)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(trimesh.exchange.stl.export_stl_ascii(mesh).encode())
    return path


def _ring(radius: float, segments: int) -> np.ndarray:
    theta = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])


def cup_mesh(
    radius: float, height: float, segments: int = 64, *, floor: bool = True
) -> trimesh.Trimesh:
    """An upright cylinder standing on z = 0 with its axis on z: the wall from 0 to ``height`` and,
    if ``floor``, the floor as a fan around the centre (an open-topped vessel; without the floor an
    open tube)."""
    n = segments
    ring = _ring(radius, n)
    vertices = [np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, height)])]
    i = np.arange(n)
    j = (i + 1) % n
    # wall quads split into two triangles each
    faces = [np.column_stack([i, n + j, j]), np.column_stack([i, n + i, n + j])]
    if floor:
        vertices.append(np.array([[0.0, 0.0, 0.0]]))
        faces.append(np.column_stack([np.full(n, 2 * n), i, j]))
    return trimesh.Trimesh(vertices=np.vstack(vertices), faces=np.vstack(faces), process=True)


def disk_mesh(radius: float, segments: int = 64, z: float = 0.0) -> trimesh.Trimesh:
    """A flat disk at height ``z``, a fan around its centre (a piston's face)."""
    n = segments
    vertices = np.vstack([np.column_stack([_ring(radius, n), np.full(n, z)]), [[0.0, 0.0, z]]])
    i = np.arange(n)
    return trimesh.Trimesh(
        vertices=vertices, faces=np.column_stack([np.full(n, n), i, (i + 1) % n]), process=True
    )
