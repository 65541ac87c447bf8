"""Curved skin: the skin's shape operator for the coats that ask for it (``curved``).

Over curved skin a path from the skin leaves the fur layer sooner than over flat skin,
most at grazing (docs/MODEL.md, "Curved skin"), so the coat's opacity needs the
skin's curvature. :func:`with_curvature` gives it to every coat with ``curved``
true: on triangle meshes per vertex, as two mesh attributes (``vertex_curvature``:
K_xx, K_yy, K_zz; ``vertex_curvature_shear``: K_yz, K_xz, K_xy; the world-space
shape operator estimated from the vertex normals), on spheres (I / R) and cylinders
((I - a a^T) / r, a the axis) as constants, on other shapes zero (flat). The
package's loaders (fakefur_mi.load_file / load_dict, the ``fakefur`` command, the fit
and the live view) call it.
"""

from __future__ import annotations

from typing import Optional, TYPE_CHECKING
from types import ModuleType

import numpy as np

from .mesh import mesh_arrays
from .params import FakeFurError, is_coat

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi

DIAGONAL = 'vertex_curvature'
SHEAR = 'vertex_curvature_shear'
DIVERGENCE = 'vertex_hair_divergence'


def vertex_mean(face_values: np.ndarray, f: np.ndarray, area: np.ndarray,
                vertex_count: int) -> np.ndarray:
    """Per-vertex means of per-face values (F, ...) over the faces around each vertex,
    weighted by the faces' areas (F,)."""
    w = area.reshape((-1,) + (1,) * (np.ndim(face_values) - 1))
    out = np.zeros((vertex_count,) + np.shape(face_values)[1:])
    weight = np.zeros(vertex_count)
    for k in range(3):
        np.add.at(out, f[:, k], face_values * w)
        np.add.at(weight, f[:, k], area)
    return out / np.maximum(weight, 1e-30).reshape((-1,) + (1,) * (out.ndim - 1))


def shape_operator(v: np.ndarray, f: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per-vertex world-space shape operators (V, 3, 3) of a triangle mesh with vertex
    normals ``n``: on each face the 2x2 operator that maps its edges to the changes of
    the normal along them (least squares over the three edges, as Rusinkiewicz 2004),
    averaged over the faces around a vertex by area and projected into the vertex's
    tangent plane. Positive where the mesh is convex (normals pointing outwards)."""
    v = np.asarray(v, np.float64)
    n = np.asarray(n, np.float64)
    f = np.asarray(f, np.int64)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(fn, axis=1)
    fn /= np.maximum(2.0 * area, 1e-30)[:, None]
    u = p1 - p0
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-30)
    w = np.cross(fn, u)
    a = np.zeros((len(f), 6, 3))
    b = np.zeros((len(f), 6))
    for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
        e = v[f[:, j]] - v[f[:, i]]
        dn = n[f[:, j]] - n[f[:, i]]
        eu, ew = np.sum(e * u, 1), np.sum(e * w, 1)
        # [eu ew 0; 0 eu ew] (k_uu, k_uw, k_ww) = (dn.u, dn.w)
        a[:, 2 * k, 0], a[:, 2 * k, 1] = eu, ew
        a[:, 2 * k + 1, 1], a[:, 2 * k + 1, 2] = eu, ew
        b[:, 2 * k], b[:, 2 * k + 1] = np.sum(dn * u, 1), np.sum(dn * w, 1)
    ata = np.einsum('fki,fkj->fij', a, a) + 1e-12 * np.eye(3)
    atb = np.einsum('fki,fk->fi', a, b)
    kuu, kuw, kww = np.linalg.solve(ata, atb[..., None])[..., 0].T
    uu = np.einsum('fi,fj->fij', u, u)
    ww = np.einsum('fi,fj->fij', w, w)
    uw = np.einsum('fi,fj->fij', u, w)
    kf = (kuu[:, None, None] * uu + kuw[:, None, None] * (uw + uw.transpose(0, 2, 1))
          + kww[:, None, None] * ww)
    kv = vertex_mean(kf, f, area, len(v))
    proj = np.eye(3)[None] - np.einsum('vi,vj->vij', n, n)
    return proj @ kv @ proj


def hair_divergence(v: np.ndarray, f: np.ndarray, n: np.ndarray,
                    t: np.ndarray) -> np.ndarray:
    """Per-vertex surface divergence of the tangential part of a hair field (V,) of a
    triangle mesh: ``t`` (V, 3) the hair direction at the vertices (normalised here),
    ``n`` the unit vertex normals. T_t = T - (T.n) n at each vertex, interpolated
    linearly over each face, has the divergence sum_i grad(lambda_i) . T_t,i there
    (lambda_i the barycentric coordinates); averaged over the faces around a vertex by
    area. The curvature's own spreading of the hairs, along the normal, is the coat's
    thinning with height (docs/MODEL.md, "The hair field's divergence")."""
    v = np.asarray(v, np.float64)
    n = np.asarray(n, np.float64)
    f = np.asarray(f, np.int64)
    t = np.asarray(t, np.float64)
    t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-30)
    tt = t - np.sum(t * n, 1)[:, None] * n
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(fn, axis=1)
    unit = fn / np.maximum(area2, 1e-30)[:, None]
    div = np.zeros(len(f))
    for k in range(3):
        # grad lambda_k = N x (opposite edge) / (2 A), the edge from corner k+1 to k+2
        edge = v[f[:, (k + 2) % 3]] - v[f[:, (k + 1) % 3]]
        grad = np.cross(unit, edge) / np.maximum(area2, 1e-30)[:, None]
        div += np.sum(grad * tt[f[:, k]], 1)
    return vertex_mean(div, f, 0.5 * area2, len(v))


def packed(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(diagonal (..., 3), shear (..., 3)) of symmetric operators k (..., 3, 3)."""
    k = 0.5 * (k + np.swapaxes(k, -1, -2))
    return (np.stack([k[..., 0, 0], k[..., 1, 1], k[..., 2, 2]], -1),
            np.stack([k[..., 1, 2], k[..., 0, 2], k[..., 0, 1]], -1))


def constant_curvature(mi: ModuleType, shape: mi.Shape) -> tuple[np.ndarray, np.ndarray]:
    """(diagonal, shear) float64 (3,) of a sphere (I / R), a cylinder ((I - a a^T) / r)
    or any other shape that is not a mesh (zero: flat)."""
    k = np.zeros((3, 3))
    if shape.class_name() in ('Sphere', 'Cylinder'):
        m = np.array(mi.traverse(shape)['to_world'].matrix, np.float64).reshape(4, 4)
        radius = float(np.linalg.norm(m[:3, 0]))
        k = np.eye(3) / radius
        if shape.class_name() == 'Cylinder':
            axis = m[:3, 2] / np.linalg.norm(m[:3, 2])
            k -= np.outer(axis, axis) / radius
    return packed(k)


def mesh_curvature(mi: ModuleType, shape: mi.Shape,
                   arrays: tuple[np.ndarray, np.ndarray, np.ndarray]
                   ) -> tuple[tuple[None, mi.Texture], ...]:
    """Add the two curvature attributes to a mesh (``arrays``: its mesh_arrays); the
    coat's (diagonal, shear) pair of (None, mesh_attribute texture) that read them."""
    diag, shear = packed(shape_operator(*arrays))
    for name, data in ((DIAGONAL, diag), (SHEAR, shear)):
        if not shape.has_attribute(name):
            shape.add_attribute(name, 3, data.astype(np.float32).ravel())
    return tuple((None, mi.load_dict({'type': 'mesh_attribute', 'name': name}))
                 for name in (DIAGONAL, SHEAR))


def mesh_divergence(mi: ModuleType, shape: mi.Shape, attribute: str,
                    arrays: tuple[np.ndarray, np.ndarray, np.ndarray]) -> mi.Texture:
    """Add the hair field's divergence (mesh attribute ``attribute``, world space) to a
    mesh as an attribute (``arrays``: its mesh_arrays); the mesh_attribute texture that
    reads it."""
    if not shape.has_attribute(DIVERGENCE):
        v, f, n = arrays
        t = np.array(shape.attribute_buffer(attribute), np.float64).reshape(-1, 3)
        shape.add_attribute(DIVERGENCE, 1,
                            hair_divergence(v, f, n, t).astype(np.float32).ravel())
    return mi.load_dict({'type': 'mesh_attribute', 'name': DIVERGENCE})


def field_attribute(coat: mi.BSDF) -> Optional[str]:
    """The world-space vertex attribute that holds ``coat``'s hair direction, or None
    (a constant, local or combed tangent: no field known at the vertices)."""
    name = coat.tangent_attribute
    if name is None or coat.tangent_space != 'world' or not name.startswith('vertex_'):
        return None
    return name


def with_curvature(scene: mi.Scene) -> mi.Scene:
    """Give each coat with ``curved`` (and no curvature of its own) its shape's
    curvature; ``scene`` is changed in place and returned. A coat on several shapes
    (Mitsuba's loaders merge identical ones) is refused if they are not all meshes or
    not all of the same constant curvature; a curved coat on a shape placed by
    instances is refused."""
    import drjit as dr
    import mitsuba as mi
    seen: dict[int, tuple[mi.BSDF, str, bool, np.ndarray]] = {}
    for shape in scene.shapes():
        coat = shape.bsdf()
        if not (is_coat(coat) and coat.wants_curvature):
            continue
        # a mesh with its vertices in reach (Mitsuba's rectangle is a mesh without: flat)
        mesh = shape.is_mesh() and 'vertex_positions' in mi.traverse(shape).keys()
        const = np.zeros(6) if mesh else np.concatenate(constant_curvature(mi, shape))
        arrays = mesh_arrays(mi, shape) if mesh else None
        field = None if coat.divergence_given else field_attribute(coat)
        if id(coat) in seen:  # the coat held in seen: its id stays its own
            _, other, other_mesh, other_const = seen[id(coat)]
            same = (mesh and other_mesh) or (not mesh and not other_mesh and np.allclose(
                const, other_const, rtol=1e-6, atol=1e-9))
            if not same:
                raise FakeFurError(
                    f'fakefur: the curved coat "{coat.id()}" is on shapes "{other}" and '
                    f'"{shape.id()}" of different curvature (Mitsuba merges identical '
                    'coats): give them coats that differ, or load with optimize=False')
            if mesh:  # the same textures read this mesh's own
                assert arrays is not None
                mesh_curvature(mi, shape, arrays)
                if field:
                    mesh_divergence(mi, shape, field, arrays)
            continue
        seen[id(coat)] = (coat, shape.id(), mesh, const)
        if mesh:
            assert arrays is not None
            coat.set_curvature(*mesh_curvature(mi, shape, arrays))
            if field:
                coat.set_divergence(mesh_divergence(mi, shape, field, arrays))
        else:
            coat.set_curvature(*((dr.opaque(mi.Vector3f, [float(c) for c in x]), None)
                                 for x in (const[:3], const[3:])))
    # with instances in the scene, a curved coat that no shape of the scene holds is on
    # a shape placed by them (a shapegroup's): its skin would silently render flat
    if any(shape.class_name() == 'Instance' for shape in scene.shapes()):
        for key, (_, _, node, _) in mi.traverse(scene).properties.items():
            if is_coat(node) and node.wants_curvature and id(node) not in seen:
                raise FakeFurError(
                    f'fakefur: the curved coat "{node.id()}" is on a shape placed by '
                    'instances (a shapegroup), whose curvature the loaders cannot give it: '
                    'give that shape a mesh of its own, or drop "curved"')
    return scene
