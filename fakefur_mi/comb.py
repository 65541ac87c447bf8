"""Comb a coat onto any mesh: a smooth per-vertex hair direction from simple intent.

Meshes without UVs (most animal meshes one finds: positions and faces only) have
no usable ``dp/du``, so ``tangent_space="local"`` speckles from triangle to
triangle. This module writes the hair direction as a per-vertex field that the
``fakefur`` BSDF reads with ``tangent_space="world"`` (the PLY properties
``hair_x, hair_y, hair_z``, which Mitsuba loads as the attribute ``vertex_hair``).

The field comes from the user's intent, smoothed over the surface:

1. at each vertex, an intent direction ``d``: the comb direction (say head to
   tail), or the direction away from a point (``origin``, say the nose: a
   root-to-tip axis that follows a curved body), plus ``down`` times the mesh's
   down direction, so that the hair turns down the flanks and the limbs;
2. ``d`` projected into the vertex's tangent plane; where it is nearly normal to
   the skin (the projection keeps under ``MIN_TANGENT`` of its length) it says
   little, and the vertex is left for the smoothing to fill in;
3. smoothed with the vector heat method (Sharp, Soliman and Crane 2019, through
   potpourri3d): one step of diffusion with the connection Laplacian, which
   transports tangent vectors along the surface, over ``smooth`` mean edge
   lengths;
4. normalised and lifted out of the skin by ``lift`` degrees:
   ``h = cos(lift) t + sin(lift) n``.

``comb_field`` works on arrays; ``comb_mesh_file`` reads any mesh Mitsuba reads
(OBJ, PLY, ``.serialized``) and writes a binary PLY. The ``fakefur comb``
command is a parser over the latter.
"""

from __future__ import annotations

import math
import os
import re
from typing import Any, Optional, Sequence, Union

import numpy as np

Vec3 = Union[Sequence[float], np.ndarray]  # a 3-vector as the caller gives it
DEFAULT_DOWN = 1.0     # weight of "down the flanks and limbs" against the comb
DEFAULT_LIFT = 20.0    # degrees out of the skin
DEFAULT_SMOOTH = 4.0   # diffusion length, in mean edge lengths
# Vertices whose intent, projected into the skin, keeps less than this fraction of
# its length (the intent within ~17 degrees of the normal) are not sources.
MIN_TANGENT = 0.3


class CombError(ValueError):
    """Bad input to the comb: one line naming the problem."""


# -- the field -------------------------------------------------------------------

def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def default_comb(vertices: np.ndarray, up: Vec3 = (0.0, 1.0, 0.0)) -> tuple[float, ...]:
    """Along the longest horizontal side of the bounding box, towards its negative end."""
    u = _unit(np.asarray(up, np.float64))
    ext = vertices.max(axis=0) - vertices.min(axis=0)
    # horizontal extent of each coordinate axis
    axes = np.eye(3)
    horizontal = axes - np.outer(axes @ u, u)
    score = np.linalg.norm(horizontal, axis=1) * ext
    axis = int(np.argmax(score))
    return tuple(-axes[axis])


def intent_directions(vertices: np.ndarray, comb: Optional[Vec3] = None,
                      origin: Optional[Vec3] = None, down: float = DEFAULT_DOWN,
                      up: Vec3 = (0.0, 1.0, 0.0)) -> np.ndarray:
    """The unprojected intent direction at each vertex (N, 3)."""
    u = _unit(np.asarray(up, np.float64))
    if origin is not None:
        d = _unit(vertices - np.asarray(origin, np.float64))
    else:
        c = np.asarray(comb if comb is not None else default_comb(vertices, u), np.float64)
        if not np.all(np.isfinite(c)) or np.linalg.norm(c) < 1e-12:
            raise CombError('the comb direction must be a non-zero vector, got '
                            + ', '.join(f'{x:g}' for x in np.ravel(c)))
        d = np.broadcast_to(_unit(c), vertices.shape)
    return d - down * u


def usable_faces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """(faces, dropped): the triangles the smoothing can use, and how many of them it
    cannot: those of no area (collinear or repeated corners: area at most 1e-6 of the
    squared mean edge length, float32's round-off of a collinear triangle as a file
    holds it) and repeats of a triangle already listed (the same three
    corners in any order, which would make an edge the solver refuses)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    e = v[f[:, [1, 2, 0]]] - v[f]
    scale = float(np.mean(np.linalg.norm(e, axis=2))) if len(f) else 0.0
    area = 0.5 * np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
    ok = area > 1e-6 * scale * scale
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    unique = np.zeros(len(f), bool)
    unique[first] = True
    keep = ok & unique
    return f[keep], int(len(f) - keep.sum())


def weld(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unique positions, their index for each input vertex, faces over them)."""
    uniq, inverse = np.unique(vertices, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    f = inverse[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, inverse, f[keep]


def split_fans(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces over vertices split so that each vertex has one fan of triangles.

    A vertex where two sheets of triangles touch only at a point (an hourglass:
    often made by welding a seam) is not manifold, and the vector heat solver
    needs a manifold mesh. Corners of a vertex are joined across the edges their
    triangles share; each group of joined corners becomes its own vertex.
    Returns (new faces, the original vertex of each new vertex).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    nf = len(faces)
    corner_vertex = faces.ravel()
    # half-edge k of face i runs from corner 3i+k to corner 3i+(k+1)%3
    c0 = (3 * np.arange(nf)[:, None] + np.arange(3)[None, :]).ravel()
    c1 = (3 * np.arange(nf)[:, None] + (np.arange(3)[None, :] + 1) % 3).ravel()
    a, b = corner_vertex[c0], corner_vertex[c1]
    key = np.minimum(a, b) * np.int64(n_vertices) + np.maximum(a, b)
    order = np.argsort(key, kind='stable')
    ks = key[order]
    same = np.nonzero(ks[1:] == ks[:-1])[0]  # consecutive half-edges on one edge
    h1, h2 = order[same], order[same + 1]
    row_parts: list[np.ndarray] = []
    col_parts: list[np.ndarray] = []
    for x, y in ((c0, c0), (c1, c1), (c0, c1), (c1, c0)):
        # join the corners of the same vertex on the two triangles of an edge
        ok = corner_vertex[x[h1]] == corner_vertex[y[h2]]
        row_parts.append(x[h1][ok])
        col_parts.append(y[h2][ok])
    rows, cols = np.concatenate(row_parts), np.concatenate(col_parts)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * nf, 3 * nf))
    _, label = connected_components(graph, directed=False)
    # one new vertex per (component); components never span two vertices
    uniq, new_id = np.unique(label, return_inverse=True)
    source = np.zeros(len(uniq), np.int64)
    source[new_id] = corner_vertex
    return new_id.reshape(nf, 3), source


def comb_field(vertices: np.ndarray, faces: np.ndarray, comb: Optional[Vec3] = None,
               origin: Optional[Vec3] = None, down: float = DEFAULT_DOWN,
               up: Vec3 = (0.0, 1.0, 0.0), lift: float = DEFAULT_LIFT,
               smooth: float = DEFAULT_SMOOTH) -> tuple[np.ndarray, np.ndarray]:
    """(hair directions (N, 3), vertex normals (N, 3)) for a triangle mesh.

    ``vertices`` (N, 3) float, ``faces`` (F, 3) int. Vertices at the same position
    (UV or normal seams) are welded for the smoothing and get the same direction.
    The hair is unit length and makes the angle ``lift`` (degrees) with the skin:
    ``h . n = sin(lift)``.
    """
    import potpourri3d as pp3d
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise CombError(f'a mesh needs vertices of shape (N >= 3, 3), got {v.shape}')
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1:
        raise CombError(f'a mesh needs triangles of shape (F >= 1, 3), got {f.shape}')
    if not (0.0 <= lift < 90.0):
        raise CombError(f'"lift" must be in [0, 90) degrees, got {lift:g}')
    if not (math.isfinite(down) and down >= 0):
        raise CombError(f'"down" must be >= 0, got {down:g}')
    if not (math.isfinite(smooth) and smooth > 0):
        raise CombError(f'"smooth" must be > 0, got {smooth:g}')
    bad = np.nonzero(~np.all(np.isfinite(v), axis=1))[0]
    if len(bad):
        raise CombError(f'the mesh has {len(bad)} vertices that are not finite numbers (the '
                        f'first: vertex {bad[0]}, ' + ', '.join(f'{c:g}' for c in v[bad[0]]) + ')')
    if f.min() < 0 or f.max() >= len(v):
        raise CombError(f'the mesh\'s triangles name vertices from {f.min()} to {f.max()}, '
                        f'and it has {len(v)}')
    f, dropped = usable_faces(v, f)
    if len(f) == 0:
        raise CombError(f'the mesh has no triangle of non-zero area (all {dropped} are '
                        'degenerate or repeated)')
    uniq, inverse, fw = weld(v, f)
    fs, source = split_fans(fw, len(uniq))
    pos = uniq[source]
    try:
        solver = pp3d.MeshVectorHeatSolver(pos, fs, t_coef=smooth * smooth)
    except Exception as e:
        # geometry-central's words, without its assertion's source file and line
        why = re.sub(r'^.*?GC_SAFETY_ASSERT FAILURE from \S+ - ', '', str(e))
        raise CombError(f'the vector heat solver rejected the mesh: {why}') from None
    bx, by, bn = (np.asarray(a, np.float64) for a in solver.get_tangent_frames())
    d = intent_directions(pos, comb, origin, down, up)
    tangent = np.stack([np.sum(d * bx, axis=1), np.sum(d * by, axis=1)], axis=1)
    # The solver diffuses unit directions: only where the intent lies well in the
    # skin does it say which way the hair goes; elsewhere the smoothing fills in.
    length = np.linalg.norm(tangent, axis=1) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    sources = np.nonzero(length > MIN_TANGENT)[0]
    if len(sources) == 0:
        raise CombError('the comb direction is normal to the skin everywhere: it says '
                        'nothing about which way the hair lies')
    smoothed = np.asarray(solver.transport_tangent_vectors(sources, tangent[sources]),
                          np.float64)
    t = smoothed[:, :1] * bx + smoothed[:, 1:2] * by
    ok = np.linalg.norm(t, axis=1) > 1e-9
    t = np.where(ok[:, None], _unit(t), bx)  # a singular point of the comb: any tangent
    a = math.radians(lift)
    hair = _unit(math.cos(a) * t + math.sin(a) * bn)
    # back to the caller's vertices: each welded vertex takes one of its fans' values
    # (they differ only at hourglass points); a vertex no triangle uses, its own z
    rep = -np.ones(len(uniq), np.int64)
    rep[source[::-1]] = np.arange(len(source))[::-1]
    idx = rep[inverse]
    out_h = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    out_n = out_h.copy()
    has = idx >= 0
    out_h[has] = hair[idx[has]]
    out_n[has] = bn[idx[has]]
    return out_h, out_n


# -- meshes in and out -----------------------------------------------------------

def read_mesh(path: str) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """(positions (N, 3), faces (F, 3), UVs (N, 2) or None) of a mesh Mitsuba reads."""
    import mitsuba as mi
    if not os.path.isfile(path):
        raise CombError(f'mesh "{path}" does not exist')
    if os.path.getsize(path) == 0:
        raise CombError(f'mesh "{path}" is empty')
    ext = os.path.splitext(path)[1].lower()
    kinds = {'.obj': 'obj', '.ply': 'ply', '.serialized': 'serialized'}
    if ext not in kinds:
        raise CombError(f'mesh "{path}" must be an .obj, .ply or .serialized file')
    if mi.variant() is None:
        mi.set_variant('scalar_rgb')
    try:
        mesh = mi.load_dict({'type': kinds[ext], 'filename': os.path.abspath(path)})
    except Exception as e:
        from .scene import mitsuba_message
        raise CombError(f'cannot load mesh "{path}": {mitsuba_message(e)}') from None
    params = mi.traverse(mesh)
    v = np.array(params['vertex_positions'], np.float64).reshape(-1, 3)
    f = np.array(params['faces'], np.int64).reshape(-1, 3)
    uv = None
    if 'vertex_texcoords' in params.keys():
        t = np.array(params['vertex_texcoords'], np.float64)
        if t.size == 2 * len(v):
            uv = t.reshape(-1, 2)
    return v, f, uv


def write_ply(path: str, vertices: np.ndarray, normals: np.ndarray, hair: np.ndarray,
              faces: np.ndarray, uv: Optional[np.ndarray] = None,
              comment: str = 'made by fakefur comb') -> None:
    """A binary little-endian PLY: positions, normals, UVs (if given), hair_x/y/z."""
    props = ['x', 'y', 'z', 'nx', 'ny', 'nz'] + (['u', 'v'] if uv is not None else []) + \
        ['hair_x', 'hair_y', 'hair_z']
    header = ('ply\nformat binary_little_endian 1.0\n' + f'comment {comment}\n' +
              f'element vertex {len(vertices)}\n' +
              ''.join(f'property float {c}\n' for c in props) +
              f'element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n')
    cols = [vertices, normals] + ([uv] if uv is not None else []) + [hair]
    vert = np.concatenate(cols, axis=1).astype('<f4')
    face = np.zeros(len(faces), dtype=[('n', 'u1'), ('i', '<i4', 3)])
    face['n'] = 3
    face['i'] = faces
    with open(path, 'wb') as fh:
        fh.write(header.encode('ascii'))
        fh.write(vert.tobytes())
        fh.write(face.tobytes())


def comb_mesh_file(path: str, out: str, comb: Optional[Vec3] = None,
                   origin: Optional[Vec3] = None, down: float = DEFAULT_DOWN,
                   lift: float = DEFAULT_LIFT, smooth: float = DEFAULT_SMOOTH,
                   up: Vec3 = (0.0, 1.0, 0.0)) -> dict[str, Any]:
    """Comb the mesh at ``path`` and write it to ``out`` (PLY) atomically; a summary dict."""
    from .images import ImageError, atomic_outputs
    if os.path.splitext(out)[1].lower() != '.ply':
        raise CombError(f'output "{out}" must end in .ply')
    v, f, uv = read_mesh(path)
    try:
        hair, normals = comb_field(v, f, comb, origin, down, up, lift, smooth)
    except CombError as e:
        raise CombError(f'mesh "{path}": {e}') from None
    try:
        with atomic_outputs([out]) as (tmp,):
            write_ply(tmp, v, normals, hair, f, uv,
                      comment=f'combed by fakefur comb from {os.path.basename(path)}')
    except ImageError as e:
        raise CombError(str(e)) from None
    if origin is not None:
        intent = 'away from ' + ','.join(f'{c:g}' for c in origin)
    else:
        c = comb if comb is not None else default_comb(v, up)
        intent = 'along ' + ','.join(f'{x + 0.0:g}' for x in c)
    return {'vertices': len(v), 'faces': len(f), 'intent': intent + f', down {down:g}',
            'dropped': usable_faces(v, f)[1]}
