"""What the package reads of a triangle mesh: its arrays, its attributes, what keeps a
furred mesh from showing its coat, and its faces' neighbours.

Plain numpy on a loaded Mitsuba mesh's own buffers (world space), which every mesh
has, also those that ``traverse`` hands out only as a transform (Mitsuba's rectangle).
The loaders (fakefur_mi/load.py) check each furred mesh once (:func:`check_furred_mesh`);
curved skin (fakefur_mi/curvature.py), the layer's shells (fakefur_mi/shells.py) and the
shell BSDF's walk over the skin read the arrays.
"""

from __future__ import annotations

from typing import Optional, TYPE_CHECKING
from types import ModuleType

import numpy as np

from .params import FakeFurError, shape_name

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


def mesh_attributes(mi: ModuleType, shape: mi.Shape) -> list[str]:
    """Names of a mesh's vertex and face attributes (as mesh_attribute reads them)."""
    builtin = {'vertex_positions', 'vertex_normals', 'vertex_texcoords', 'faces'}
    return [k for k in mi.traverse(shape).keys()
            if k.startswith(('vertex_', 'face_')) and k not in builtin]


def mesh_arrays(mi: ModuleType, shape: mi.Shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3), unit vertex normals (V, 3)) of a triangle mesh,
    float64; the normals area-weighted from the faces where the mesh has none. Read
    from the mesh's own buffers (world space), which every Mitsuba mesh has, also
    those that ``traverse`` hands out only as a transform (Mitsuba's rectangle)."""
    v = np.array(shape.vertex_positions_buffer(), np.float64).reshape(-1, 3)
    f = np.array(shape.faces_buffer(), np.int64).reshape(-1, 3)
    if shape.has_vertex_normals():
        n = np.array(shape.vertex_normals_buffer(), np.float64).reshape(-1, 3)
    else:
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n = np.zeros_like(v)
        for k in range(3):
            np.add.at(n, f[:, k], fn)
    return v, f, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def mesh_problem(shape: mi.Shape) -> Optional[str]:
    """Why a furred mesh cannot show its coat, or None: vertices that are not finite
    numbers (NaN, infinite), or no area at all (every face degenerate). Mitsuba loads
    both and renders nothing where the coat should be, without a word."""
    if not shape.is_mesh():
        return None
    v = np.array(shape.vertex_positions_buffer(), np.float64).reshape(-1, 3)
    bad = np.nonzero(~np.all(np.isfinite(v), axis=1))[0]
    if len(bad):
        return (f'{len(bad)} of its {len(v)} vertices are not finite numbers (the first: '
                f'vertex {bad[0]})')
    f = np.array(shape.faces_buffer(), np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 'it has no triangles'
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1)
    if not np.any(area > 0.0):
        return f'it has no area: all its {len(f)} triangles are degenerate'
    return None


def check_furred_mesh(shape: mi.Shape) -> None:
    """Raise FakeFurError (one line) where a furred mesh cannot show its coat
    (mesh_problem)."""
    problem = mesh_problem(shape)
    if problem:
        raise FakeFurError(f'fakefur: the furred {shape_name(shape)} cannot show its coat: '
                           f'{problem}')


NO_FACE = 0xFFFFFFFF


def face_neighbours(f: np.ndarray) -> np.ndarray:
    """(F, 3) uint32: for each face the face across the edge opposite each of its
    corners (corner k's edge joins corners k + 1 and k + 2), NO_FACE on a boundary
    (and on an edge that more than two faces share)."""
    f = np.asarray(f, np.int64)
    nf = len(f)
    a = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    b = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    key = np.minimum(a, b) * (int(f.max()) + 1) + np.maximum(a, b)
    slot = np.concatenate([np.arange(nf) * 3 + k for k in range(3)])
    order = np.argsort(key, kind='stable')
    key, slot = key[order], slot[order]
    out = np.full(3 * nf, NO_FACE, np.uint32)
    same = key[1:] == key[:-1]
    # an edge of exactly two faces: a run of two equal keys
    alone_before = np.concatenate([[True], ~same[:-1]])
    alone_after = np.concatenate([~same[1:], [True]])
    pair = same & alone_before & alone_after
    i = np.nonzero(pair)[0]
    out[slot[i]] = slot[i + 1] // 3
    out[slot[i + 1]] = slot[i] // 3
    return out.reshape(nf, 3)


def vertex_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """A third of the area of the faces around each vertex."""
    a = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                             axis=1)
    out = np.zeros(len(v))
    for k in range(3):
        np.add.at(out, f[:, k], a / 3.0)
    return out
