"""Explicit strands from fakefur's parameters: real fur to hold fake fur against.

``grow`` plants hairs on any Mitsuba mesh: roots drawn uniformly by area with
the mesh's own ``sample_position``, ``density`` per unit area, each a straight
tapered strand from ``radius_base`` to ``radius_tip`` along the hair direction
at its root (the mesh attribute ``vertex_hair``, world space, or one constant
direction in the mesh's local shading frame) for ``length``. ``write`` stores
them as a Mitsuba ``linearcurve`` file and their directions as a ``.npy`` file
for the ``fakefur_strand`` BSDF; ``strand_scene`` turns a fakefur dict scene
into the same scene with strands over a Lambertian skin. ``hybrid_scene``
(fakefur_mi.hybrid) is the hybrid: for the scene's camera, strands only
where hairs are resolved or in silhouette, fake fur for the rest of the density.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Sequence, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


BATCH = 1 << 21  # roots per Mitsuba call: bounds the JIT's memory
DEFAULT_HAIR = (0.637597, 0.287441, 0.177888)  # fakefur's default hair colour, linear
FAR = 30.0  # coverage rays start this far out: above the tallest hair even at 85 degrees


@dataclass
class Strands:
    roots: np.ndarray      # (N, 3) float32, on the skin
    tangents: np.ndarray   # (N, 3) float32, unit hair directions (world)
    length: float
    radius_base: float
    radius_tip: float
    seconds: float = 0.0   # time taken to grow them
    normals: Optional[np.ndarray] = None  # (N, 3) float32, the skin's shading normals at the roots

    def __len__(self) -> int:
        return len(self.roots)

    @property
    def tips(self) -> np.ndarray:
        return self.roots + self.tangents * self.length

    @property
    def hair_area(self) -> float:
        return self.length * (self.radius_base + self.radius_tip)


def strand_count(area: float, density: float, rng: np.random.Generator) -> int:
    """A Poisson number of hairs for ``density`` per unit area over ``area``."""
    return int(rng.poisson(density * area))


def spread_directions(t: np.ndarray, spread_degrees: float, rng: np.random.Generator,
                      normals: Optional[np.ndarray] = None) -> np.ndarray:
    """Unit directions (N, 3) turned from ``t`` (N, 3, unit) by fakefur's ``spread``: von
    Mises-Fisher about each, concentration 1 / sigma^2 (sigma in radians), drawn exactly
    (the inverse CDF of T'.T, a uniform azimuth). A hair turned into the skin (``normals``
    at the roots) is mirrored out of it: hairs do not grow inwards."""
    if spread_degrees <= 0 or len(t) == 0:
        return t
    k = 1.0 / math.radians(spread_degrees) ** 2
    u = rng.random(len(t))
    w = 1.0 + np.log(u + (1.0 - u) * math.exp(-2.0 * k)) / k
    phi = rng.random(len(t)) * (2.0 * math.pi)
    t = t.astype(np.float64)
    helper = np.where(np.abs(t[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = np.cross(t, helper)
    a /= np.linalg.norm(a, axis=1)[:, None]
    b = np.cross(t, a)
    r = np.sqrt(np.maximum(1.0 - w * w, 0.0))
    out = (w[:, None] * t + (r * np.cos(phi))[:, None] * a + (r * np.sin(phi))[:, None] * b)
    if normals is not None:
        n = normals.astype(np.float64)
        inward = np.minimum(np.sum(out * n, axis=1), 0.0)
        out = out - 2.0 * inward[:, None] * n
    return (out / np.linalg.norm(out, axis=1)[:, None]).astype(np.float32)


def grow(mesh: mi.Mesh, density: float, length: float, radius_base: float,
         radius_tip: float, seed: int = 0, attribute: str = 'vertex_hair',
         tangent: Optional[Sequence[float]] = None,
         direction: Optional[Callable[[mi.SurfaceInteraction3f], mi.Vector3f]] = None,
         spread: float = 0.0) -> Strands:
    """Grow strands on ``mesh`` (a Mitsuba mesh in a JIT variant).

    The hair direction is the mesh attribute ``attribute`` (world space) or, if
    ``tangent`` is given, that constant vector in the local shading frame at the
    root (x along dp/du, z the normal), as fakefur's ``tangent_space=local``; or, if
    ``direction`` is given, ``direction(si)`` (world space; a coat's hair_direction).
    ``spread`` (degrees, fakefur's): each hair turned from that direction by
    :func:`spread_directions`.
    """
    import drjit as dr
    import mitsuba as mi
    from .model.core import reference_tangent
    if min(density, length, radius_base, radius_tip) < 0:
        raise ValueError('strands: density, length and radii must be >= 0')
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    n = strand_count(float(dr.slice(mesh.surface_area())), density, rng)
    # under its own id: Mitsuba renames a loaded object to its key
    scene = mi.load_dict({'type': 'scene', (mesh.id() or 'skin'): mesh})
    roots: list[np.ndarray] = []
    tangents: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    for start in range(0, n, BATCH):
        m = min(BATCH, n - start)
        u = rng.random((2, m), dtype=np.float32)
        ps = mesh.sample_position(0.0, mi.Point2f(u))
        # find the full surface interaction (triangle, barycentrics) under each root
        n_geo = ps.n
        ray = mi.Ray3f(ps.p + n_geo * 1e-3, -n_geo)
        si = scene.ray_intersect(ray)
        if direction is not None:
            t = direction(si)
        elif tangent is None:
            t = mi.Vector3f(mesh.eval_attribute_3(attribute, si))
        else:
            t = si.to_world(mi.Vector3f(*tangent))
        t = reference_tangent(t)
        dr.eval(si.p, t)
        ok = np.array(si.is_valid())  # a root whose normal misses the shape is dropped
        roots.append(np.array(si.p, dtype=np.float32).T[ok])
        n_root = np.array(si.sh_frame.n, dtype=np.float32).T[ok]
        tangents.append(spread_directions(np.array(t, dtype=np.float32).T[ok], spread, rng,
                                          n_root))
        normals.append(n_root)
    def joined(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)

    return Strands(joined(roots), joined(tangents), float(length), float(radius_base),
                   float(radius_tip), time.perf_counter() - t0, joined(normals))


def write(strands: Strands, curve_path: str, tangents_path: str) -> None:
    """A linearcurve file (two control points ``x y z radius`` per strand, a blank
    line between strands) and the per-strand directions as float32 .npy."""
    n = len(strands)
    data = np.empty((n, 8), np.float64)
    data[:, 0:3] = strands.roots
    data[:, 3] = strands.radius_base
    data[:, 4:7] = strands.tips
    data[:, 7] = strands.radius_tip
    fmt = '%.8g %.8g %.8g %.8g\n%.8g %.8g %.8g %.8g\n'
    with open(curve_path, 'w') as f:
        np.savetxt(f, data, fmt=fmt, newline='\n')
    np.save(tangents_path, strands.tangents.astype(np.float32))


def hair_sigma_a(color: Sequence[float], beta_n: float = 0.3) -> list[float]:
    """sigma_a of Mitsuba's ``hair`` BSDF for a hair of colour ``color`` (linear RGB),
    by Chiang et al. 2016's fit, eq. (9)."""
    c = np.clip(np.asarray(color, dtype=np.float64), 1e-4, 1.0)
    b = beta_n
    d = 5.969 - 0.215 * b + 2.532 * b ** 2 - 10.73 * b ** 3 + 5.574 * b ** 4 + 0.245 * b ** 5
    return list((np.log(c) / d) ** 2)


def strand_scene(fur_scene: Mapping[str, Any], shape_key: str, curve_path: str,
                 tangents_path: str, bsdf: str = 'fakefur_strand',
                 normalization: str = 'goldman') -> dict[str, Any]:
    """The dict scene ``fur_scene`` with its fakefur shape ``shape_key`` turned into a
    Lambertian skin (kd_skin * skin_color) under explicit strands.

    ``bsdf``: 'fakefur_strand' (fakefur's reference hair, for a fair comparison;
    ``normalization`` 'fibre' for the energy-conserving fibre of multi-bounce
    references) or 'hair' (Mitsuba's built-in hair BSDF, its absorption fitted to
    hair_color).
    """
    scene = dict(fur_scene)
    shape = dict(scene[shape_key])
    fur = shape['bsdf']
    assert fur['type'] == 'fakefur', 'strand_scene needs the fakefur shape'
    skin_rgb = np.asarray(fur.get('skin_color', {}).get('value', (1.0, 0.467784, 0.533276)))
    kd_skin = float(fur.get('kd_skin', 1.0))
    shape['bsdf'] = {'type': 'diffuse',
                     'reflectance': {'type': 'rgb', 'value': list(kd_skin * skin_rgb)}}
    scene[shape_key] = shape
    if bsdf == 'fakefur_strand':
        scene[shape_key + '_strands'] = strands_shape(fur, curve_path, tangents_path,
                                                      normalization)
    elif bsdf == 'hair':
        hair = fur.get('hair_color', {'type': 'rgb', 'value': list(DEFAULT_HAIR)})
        scene[shape_key + '_strands'] = {
            'type': 'linearcurve', 'filename': os.path.abspath(curve_path),
            'bsdf': {'type': 'hair', 'sigma_a': {'type': 'rgb',
                                                 'value': hair_sigma_a(hair['value'])}}}
    else:
        raise ValueError(f'strand_scene: unknown strand bsdf "{bsdf}"')
    return scene


def strands_shape(fur: Mapping[str, Any], curve_path: str, tangents_path: str,
                  normalization: str = 'goldman') -> dict[str, Any]:
    """The ``linearcurve`` shape dict of strands written by ``write``, shaded by
    ``fakefur_strand`` with the hair parameters of the fakefur dict ``fur``."""
    hair = fur.get('hair_color', {'type': 'rgb', 'value': list(DEFAULT_HAIR)})
    bsdf = {'type': 'fakefur_strand', 'tangents': os.path.abspath(tangents_path),
            'hair_color': hair, 'normalization': normalization}
    for k in ('kd', 'ks', 'exponent', 'reflect', 'transmit', 'specular_color'):
        if k in fur:
            bsdf[k] = fur[k]
    return {'type': 'linearcurve', 'filename': os.path.abspath(curve_path), 'bsdf': bsdf}
