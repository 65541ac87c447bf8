"""The fur layer past the skin: offset shells over the coats that ask for one.

A ``fakefur`` coat with ``shell`` true gets a shell at the height its hairs reach,
h = l max(T.N, 0.05), with the ``fakefur_shell`` BSDF (fakefur_mi/plugins/
fakefur_shell.py): rays that pass the skin inside the layer meet hairs with the
probability that the fibre layer gives them, and rays that reach the skin see the coat
exactly as before. :func:`shell_shape` grows one shell; the package's loaders
(fakefur_mi/load.py) add one for each such coat. Shells grow over triangle meshes
(offset along the vertex normals, per-vertex height; UVs and mesh attributes copied, so
that the coat's textures read the same values; read from the mesh's buffers, so
Mitsuba's rectangle, whose ``traverse`` gives only its transform, too), spheres and
cylinders (one height). The layer is closed where the skin is: at an open mesh's
border (a rectangle's edges) it has no side, and a ray that leaves it there meets
no hair.

The layer's shadow rays must pass the shell's null transmission, which Mitsuba's
``path`` and ``prb`` integrators do not do: :func:`volumetric` makes them ``volpath``
and ``prbvolpath`` with the same ``max_depth``, ``rr_depth`` and ``hide_emitters`` (all
that those two take) and the same id. Any other integrator is refused.
"""

from __future__ import annotations

import re
from typing import Any, Callable, Optional, TYPE_CHECKING, Union
from types import ModuleType

import numpy as np

from .mesh import mesh_arrays, mesh_attributes, vertex_areas
from .model.core import LAYER_TZ_MIN
from .model.curved import hair_curvature
from .model.layer import layer_top
from .params import FakeFurError, shape_name

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi

VOLUMETRIC = {'VolumetricSimplePathIntegrator', 'VolumetricPathIntegrator',
              'PRBVolpathIntegrator'}
# the integrators the layer's loaders replace, by plugin name, and by class name
SWAP_TYPES = {'path': 'volpath', 'prb': 'prbvolpath'}
SWAP = {'PathIntegrator': SWAP_TYPES['path'], 'PRBIntegrator': SWAP_TYPES['prb']}
HEIGHT_SPREAD = 1e-3   # relative spread of h that one sphere or cylinder may carry
ANALYTIC_SAMPLES = 1024
SPREAD = 'vertex_layer_spread'  # S of fakefur_shell on mesh shells


def own_key(shape: mi.Shape, fallback: str) -> str:
    """The key to put a loaded shape under in another scene dict: Mitsuba renames an
    object to its key, so its own id where it has one."""
    return shape.id() or fallback


def scalar(mi: ModuleType) -> bool:
    """True in Mitsuba's scalar variants, where the functions here go point by point."""
    return mi.Float is float


def _skin_points(mi: ModuleType, shape: mi.Shape, points: np.ndarray,
                 normals: np.ndarray) -> Any:
    """Surface interactions on ``shape`` under ``points`` (N, 3) along -``normals``
    (a list of them in scalar variants)."""
    import drjit as dr
    scene = mi.load_dict({'type': 'scene', own_key(shape, 'skin'): shape})
    lo, hi = np.array(shape.bbox().min), np.array(shape.bbox().max)
    eps = 1e-4 * float(np.linalg.norm(hi - lo))
    o = (points + eps * normals).astype(np.float32)
    if scalar(mi):
        return [scene.ray_intersect(mi.Ray3f([float(c) for c in p],
                                             [float(-c) for c in n]))
                for p, n in zip(o, normals)]
    ray = mi.Ray3f(mi.Point3f(o.T), mi.Vector3f((-normals).astype(np.float32).T))
    si = scene.ray_intersect(ray)
    dr.eval(si)
    return si


def _vertex_interactions(mi: ModuleType, mesh: mi.Mesh, p: np.ndarray, faces: np.ndarray,
                         normals: np.ndarray) -> Any:
    """Surface interactions at each vertex ``p`` of ``mesh`` itself (on one face around
    it)."""
    import drjit as dr
    nv = len(normals)
    face = np.zeros(nv, np.uint32)
    corner = np.zeros(nv, np.int64)
    for k in range(3):  # any face around the vertex (the last one written)
        face[faces[:, k]] = np.arange(len(faces), dtype=np.uint32)
        corner[faces[:, k]] = k
    uv = np.zeros((2, nv), np.float32)
    uv[0, corner == 1] = 1.0
    uv[1, corner == 2] = 1.0
    if scalar(mi):
        out = []
        for i in range(nv):
            pi = mi.PreliminaryIntersection3f()
            pi.t, pi.prim_index, pi.valid = 1.0, int(face[i]), True
            pi.prim_uv = mi.Point2f(float(uv[0, i]), float(uv[1, i]))
            pi.shape = mesh
            ray = mi.Ray3f([float(c) for c in p[i] + normals[i]],
                           [float(-c) for c in normals[i]])
            out.append(pi.compute_surface_interaction(ray))
        return out
    pi = dr.zeros(mi.PreliminaryIntersection3f, nv)
    pi.t = mi.Float(np.ones(nv, np.float32))
    pi.prim_index = mi.UInt32(face)
    pi.prim_uv = mi.Point2f(uv)
    pi.shape = mi.ShapePtr(mesh)
    pi.valid = mi.Bool(True)
    ray = mi.Ray3f(mi.Point3f((p + normals).astype(np.float32).T),
                   mi.Vector3f((-normals).astype(np.float32).T))
    si = pi.compute_surface_interaction(ray)
    dr.eval(si)
    return si


def coat_heights(mi: ModuleType, si: Any, coat: mi.BSDF, count: int) -> np.ndarray:
    """The layer's height of the coat at the interactions ``si`` (count,): h = l max(T.N,
    z_min), or over curved skin (a ``curved`` coat) the height its straight hairs' tips
    reach (model.layer.layer_top); NaN where si is not valid."""
    if isinstance(si, list):  # scalar variants
        return np.array([coat_heights(mi, one, coat, 1)[0] if one.is_valid() else np.nan
                         for one in si])
    valid = si.is_valid()
    p = coat.layer_params(si, valid)
    h = layer_top(p.length, p.tangent.z, hair_curvature(p))
    h = np.broadcast_to(np.array(h, dtype=np.float64), (count,)).copy()
    h[~np.array(valid)] = np.nan
    return h


def heights(mi: ModuleType, shape: mi.Shape, coat: mi.BSDF, points: np.ndarray,
            normals: np.ndarray) -> np.ndarray:
    """The coat's h at the skin under each point (N,), along -normals; NaN where the
    ray down the normal misses the skin."""
    return coat_heights(mi, _skin_points(mi, shape, points, normals), coat, len(points))


def _check_coat(shape: mi.Shape, coat: mi.BSDF) -> None:
    if not coat.has_hair_geometry:
        raise FakeFurError(f'fakefur: the fur layer of {shape_name(shape)} needs the hair '
                           'length: give "length", "radius_base" and "radius_tip" instead '
                           'of "hair_area"')


def mesh_shell(mi: ModuleType, shape: mi.Shape,
               coat: mi.BSDF) -> Callable[..., mi.Mesh]:
    """A function (name, bsdf=None) -> mesh that builds the shell: ``shape`` offset along
    its vertex normals by the coat's h, with its faces, UVs and mesh attributes, and S."""
    v, f, n = mesh_arrays(mi, shape)
    f = f.astype(np.uint32)
    h = coat_heights(mi, _vertex_interactions(mi, shape, v, f, n), coat, len(v))
    if np.all(np.isnan(h)):
        raise FakeFurError(f'fakefur: cannot find the skin of {shape_name(shape)} under its '
                           'vertices to grow the fur layer')
    h = np.where(np.isnan(h), np.nanmedian(h), h)
    shell_v = (v + h[:, None] * n).astype(np.float32)
    spread = vertex_areas(shell_v, f) / np.maximum(vertex_areas(v, f), 1e-30)
    attributes = mesh_attributes(mi, shape)

    def build(name: str, bsdf: Any = None) -> Any:  # an mi.BSDF; an mi.Mesh
        props = mi.Properties()
        if bsdf is not None:  # a mesh made in Python takes its BSDF from its properties
            props['bsdf'] = bsdf
        m = mi.Mesh(name, len(v), len(f), props, has_vertex_normals=True,
                    has_vertex_texcoords=shape.has_vertex_texcoords())
        mp = mi.traverse(m)
        # the parameters' own array types (Dr.Jit's scalar arrays in scalar variants)
        floats, ints = type(mp['vertex_positions']), type(mp['faces'])
        mp['vertex_positions'] = floats(shell_v.ravel())
        mp['vertex_normals'] = floats(n.astype(np.float32).ravel())
        mp['faces'] = ints(f.ravel())
        if shape.has_vertex_texcoords():
            mp['vertex_texcoords'] = floats(np.array(shape.vertex_texcoords_buffer(),
                                                     dtype=np.float32))
        mp.update()
        for key in attributes:
            data = np.array(shape.attribute_buffer(key), dtype=np.float32)
            count = len(v) if key.startswith('vertex_') else len(f)
            m.add_attribute(key, len(data) // count, data)
        m.add_attribute(SPREAD, 1, spread.astype(np.float32))
        return m

    return build


def analytic_shell(mi: ModuleType, shape: mi.Shape,
                   coat: mi.BSDF) -> tuple[dict[str, Any], dict[str, Any], float]:
    """(shell dict, copy dict) for a sphere or cylinder: the same shape grown by h
    about its axis (one height: the coat's h may not vary over it)."""
    import drjit as dr
    kind = shape.class_name().lower()
    rng = np.random.default_rng(0)
    u = rng.random((2, ANALYTIC_SAMPLES), dtype=np.float32)
    if scalar(mi):
        ps = [shape.sample_position(0.0, mi.Point2f(float(a), float(b))) for a, b in u.T]
        p = np.array([list(q.p) for q in ps], dtype=np.float64)
        n = np.array([list(q.n) for q in ps], dtype=np.float64)
    else:
        ps = shape.sample_position(0.0, mi.Point2f(u))
        dr.eval(ps)
        p = np.array(ps.p, dtype=np.float64).T
        n = np.array(ps.n, dtype=np.float64).T
    h = heights(mi, shape, coat, p, n)
    h = h[~np.isnan(h)]
    if len(h) == 0:
        raise FakeFurError(f'fakefur: cannot find the skin of {shape_name(shape)} to grow '
                           'the fur layer')
    if h.max() - h.min() > HEIGHT_SPREAD * h.max():
        raise FakeFurError(f'fakefur: the fur layer over {shape_name(shape)} needs one '
                           f'hair height everywhere (here h = l max(T.N, {LAYER_TZ_MIN}) is '
                           f'{h.min():.4g} to {h.max():.4g}): use a mesh')
    height = float(np.mean(h))
    m = np.array(mi.traverse(shape)['to_world'].matrix, dtype=np.float64).reshape(4, 4)
    radius = float(np.linalg.norm(m[:3, 0]))
    k = (radius + height) / radius
    scale = np.diag([k, k, k if kind == 'sphere' else 1.0, 1.0])
    to_world = mi.ScalarTransform4f((m @ scale).tolist())
    spread = k * k if kind == 'sphere' else k
    return ({'type': kind, 'to_world': to_world}, {'type': kind, 'to_world': to_world}, spread)


def shell_shape(mi: ModuleType, shape: mi.Shape, coat: mi.BSDF) -> mi.Shape:
    """The shell over ``shape`` with its fakefur_shell BSDF (a shape or a dict)."""
    _check_coat(shape, coat)
    kind = shape.class_name()
    name = shape.id() or 'shape'
    spread: Union[dict[str, str], float]  # S: a mesh attribute, or one value
    if shape.is_mesh():
        build = mesh_shell(mi, shape, coat)
        copy = build(name + '_layer')
        spread = {'type': 'mesh_attribute', 'name': SPREAD}
    elif kind in ('Sphere', 'Cylinder'):
        shell, copy, spread = analytic_shell(mi, shape, coat)
        copy = mi.load_dict(copy)
    else:
        raise FakeFurError(f'fakefur: the fur layer grows over meshes, spheres and cylinders, '
                           f'not over {shape_name(shape)}'
                           + (f' (a {kind})' if shape.id() else ''))
    ids = shape.id(), coat.id()
    bsdf = mi.load_dict({'type': 'fakefur_shell', 'coat': coat, 'skin': shape,
                         'layer': copy, 'spread': spread})
    coat.mark_layer_grown()  # its height is fixed now (LAYER_HEIGHT_PARAMS)
    shape.set_id(ids[0])  # load_dict names a loaded object after its key: undo that
    coat.set_id(ids[1])
    if shape.is_mesh():
        return build(name + '_shell', bsdf)
    return mi.load_dict(dict(shell, bsdf=bsdf))


def volumetric(mi: ModuleType, integrator: Optional[mi.Integrator]) -> mi.Integrator:
    """``integrator`` if it passes null transmission along shadow rays; ``path`` and
    ``prb`` as ``volpath`` and ``prbvolpath`` with every property they take (their
    max_depth, rr_depth and hide_emitters, the same in both) and the same id."""
    if integrator is None:  # a scene without one renders with Mitsuba's default, path
        integrator = mi.load_dict({'type': 'path'})
    name = integrator.class_name() if hasattr(integrator, 'class_name') else ''
    text = str(integrator)
    name = name or text.split('[')[0].strip()
    if name in VOLUMETRIC or text.startswith(tuple(VOLUMETRIC)):
        return integrator
    kind = next((v for k, v in SWAP.items() if name == k or text.startswith(k + '[')), None)
    if kind is None:
        raise FakeFurError(f'fakefur: the fur layer needs an integrator that takes null '
                           f'transmission along shadow rays (volpath, prbvolpath, or path and '
                           f'prb, which become those); this scene has {name or text}')
    d = {'type': kind, 'hide_emitters': bool(integrator.hide_emitters)}
    for key in ('max_depth', 'rr_depth'):
        m = re.search(key + r'\s*=\s*(\d+)', text)
        if m:
            value = int(m.group(1))
            d[key] = -1 if value >= 2 ** 31 else value
    if integrator.id():
        d['id'] = integrator.id()
    return mi.load_dict(d)
