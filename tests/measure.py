"""Measurements on explicit strands, for the tests and the validation benchmarks: the
coverage of a patch of strands, the strands a ray meets, and the fur layer's coverage
at the outline (rays past a skin's outline, the strands they meet and the layer's
opacity for them). tests/test_strands.py, test_curvature.py and test_layer.py, and
benchmarks/validation/opacity.py, curve_coverage.py and outline_coverage.py use them."""

import math

import numpy as np

from fakefur_mi.layer import own_key
from fakefur_mi.strands import FAR


def outline_rays(kind, radius, distances, rng, axis_half=0.5):
    """Parallel rays along +y that pass a sphere or a z-axis cylinder (at the origin, of
    ``radius``) ``distances`` (N,) outside its outline: (origins (N, 3), sectors (N,)),
    sectors numbering 32 arcs of the outline (sphere) or 32 pieces of its two sides
    (cylinder, |z| <= axis_half) for the spread of a strand measurement."""
    n = len(distances)
    r = radius + np.asarray(distances, np.float64)
    if kind == 'sphere':
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        o = np.stack([r * np.cos(phi), np.full(n, -10.0), r * np.sin(phi)], 1)
        sector = (phi / (2.0 * np.pi) * 32).astype(int)
    elif kind == 'cylinder':
        side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
        z = rng.uniform(-axis_half, axis_half, n)
        o = np.stack([side * r, np.full(n, -10.0), z], 1)
        sector = ((z + axis_half) / (2 * axis_half) * 16).astype(int).clip(0, 15) + \
            16 * (side > 0)
    else:
        raise ValueError(f'outline_rays: kind "{kind}" is not sphere or cylinder')
    return o, sector


def _rays(mi, origins):
    return mi.Ray3f(mi.Point3f(origins.astype(np.float32).T), mi.Vector3f(0.0, 1.0, 0.0))


def strand_hits(mi, strand_scene, skin_scene, origins):
    """Whether each ray along +y from ``origins`` meets a strand before the skin."""
    ray = _rays(mi, origins)
    t_strand = np.array(strand_scene.ray_intersect(ray).t)
    t_skin = np.array(skin_scene.ray_intersect(ray).t)
    return np.isfinite(t_strand) & (t_strand < np.where(np.isfinite(t_skin), t_skin,
                                                         np.inf) * (1.0 - 1e-6))


def layer_opacity(mi, shell, origins):
    """The layer's alpha for each ray along +y from ``origins`` (1 - the shell's null
    transmission where it enters the shell; 0 where it misses it)."""
    scene = mi.load_dict({'type': 'scene', own_key(shell, 'shell'): shell})
    si = scene.ray_intersect(_rays(mi, origins))
    valid = si.is_valid()
    tr = shell.bsdf().eval_null_transmission(si, valid)
    return np.where(np.array(valid), 1.0 - np.array(tr)[0], 0.0)


def binned(distances, values, sectors, edges):
    """(mean, standard error) of ``values`` per bin of ``distances``; the error from the
    spread of the sectors' means (strand placement and ray sampling both)."""
    mean, err = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (distances >= a) & (distances < b)
        per = np.array([values[m][sectors[m] == k].mean() for k in np.unique(sectors[m])])
        mean.append(values[m].mean())
        err.append(per.std(ddof=1) / np.sqrt(len(per)))
    return np.array(mean), np.array(err)


def measured_coverage(scene, view, half, rays, cells=8, seed=0):
    """Fraction of parallel rays from direction ``view`` (unit, towards the viewer)
    that meet a strand before the skin plane z = 0, aimed at points uniform in
    [-half, half]^2 of that plane. Returns (fraction, standard error), the error
    from the spread over cells x cells sub-squares (rays and hair placement both)."""
    import mitsuba as mi
    rng = np.random.default_rng(seed)
    q = rng.uniform(-half, half, size=(rays, 2))
    v = np.asarray(view, np.float64) / np.linalg.norm(view)
    far = FAR
    o = np.column_stack([q, np.zeros(rays)]) + far * v
    ray = mi.Ray3f(mi.Point3f(o.T.astype(np.float32)),
                   mi.Vector3f(np.tile(-v, (rays, 1)).T.astype(np.float32)))
    si = scene.ray_intersect(ray)
    t = np.array(si.t)
    hit = t < far * (1.0 - 1e-5)
    cell = (np.floor((q + half) / (2 * half) * cells).clip(0, cells - 1) @ [cells, 1])
    counts = np.bincount(cell.astype(int), minlength=cells * cells)
    per = np.bincount(cell.astype(int), weights=hit, minlength=cells * cells) / counts
    return float(hit.mean()), float(per.std(ddof=1) / math.sqrt(cells * cells))


def crossings(scene, origins, directions, step=1e-3, most=60):
    """How many strands of ``scene`` each ray meets: rays from ``origins`` along unit
    ``directions`` ((N, 3) arrays), each traced again ``step`` past every hit (more
    than a hair's width, so that no hair counts twice, and far less than the gap between
    the hairs along a ray). The mean is the coat's x(V), with no Poisson assumption
    (docs/MODEL.md); (N,) counts. Raises ValueError if a ray meets more than ``most``."""
    import mitsuba as mi
    o = np.asarray(origins, np.float64)
    d = np.asarray(directions, np.float64)
    count = np.zeros(len(o), np.int64)
    t0 = np.zeros(len(o))
    alive = np.ones(len(o), bool)
    for _ in range(most + 1):  # the last trace finds no more, or a ray met too many
        ray = mi.Ray3f(mi.Point3f((o + d * t0[:, None]).T.astype(np.float32)),
                       mi.Vector3f(d.T.astype(np.float32)))
        t = np.array(scene.ray_intersect(ray).t)
        alive &= np.isfinite(t) & (t < 1e30)
        count += alive
        t0 = np.where(alive, t0 + t + step, t0)
        if not alive.any():
            return count
    raise ValueError(f'crossings: a ray met more than {most} strands')
