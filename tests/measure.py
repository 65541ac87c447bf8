"""Measurements on explicit strands, for the tests and the validation benchmarks: the
coverage of a patch of strands, the strands a ray meets, and the fur layer's coverage
at the outline (rays past a skin's outline, the strands they meet and the layer's
opacity for them). tests/test_strands.py, test_curvature.py and test_layer.py, and
benchmarks/validation/opacity.py, curve_coverage.py and outline_coverage.py use them."""

import math
import os

import numpy as np

from fakefur_mi.shells import own_key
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


# -- a flat patch of coat: fake fur against strands grown from it -----------------

PATCH_HALF = 1.0   # the skin: a square of side 2 at z = 0, normal +z
VIEW_HALF = 0.25   # the camera's square, at the patch's centre: hairs 0.08 long stay
#                    far from its edge for light and views to 60 degrees from N


def patch_coat(d_ah, hair, skin, tangent=(1.0, 1.0, 3.0), length=0.08, rb=2e-4, rt=1e-4,
               spread=0.0):
    """A coat of ``d_ah`` = D A_h (hair_count 0, the limit that strands grown by
    Poisson sampling follow), hair and skin colours as linear RGB; other parameters
    fakefur's defaults. Hairs 0.08 long, of radii 2e-4 and 1e-4; ``spread`` degrees
    about the tangent (fakefur's, and the strands grown with it)."""
    return dict(density=d_ah / (length * (rb + rt)), length=length, radius_base=rb,
                radius_tip=rt, tangent=tuple(tangent), hair=tuple(hair), skin=tuple(skin),
                spread=float(spread))


def patch_scene(mi, coat, view, light, depth, res, **bsdf):
    """The patch under ``coat`` as fake fur (a dict scene): an orthographic camera from
    ``view`` degrees off the normal (azimuth 0), seeing VIEW_HALF about the centre;
    ``light`` 'sky' (a uniform white environment of radiance 1) or (theta, phi) in
    degrees, a directional light of irradiance 1 from there; ``path`` to ``depth``
    (Russian roulette from 16). ``bsdf``: fakefur parameters beside the coat's."""
    t = math.radians(view)
    origin = [5.0 * math.sin(t), 0.0, 5.0 * math.cos(t)]
    to_world = mi.ScalarTransform4f().look_at(origin=origin, target=[0, 0, 0], up=[0, 1, 0])
    if light == 'sky':
        emitter = {'type': 'constant', 'radiance': 1.0}
    else:
        th, ph = (math.radians(a) for a in light)
        emitter = {'type': 'directional', 'irradiance': 1.0, 'direction': [
            -math.sin(th) * math.cos(ph), -math.sin(th) * math.sin(ph), -math.cos(th)]}
    fur = dict({'type': 'fakefur', 'density': coat['density'], 'length': coat['length'],
                'radius_base': coat['radius_base'], 'radius_tip': coat['radius_tip'],
                'hair_count': 0, 'tangent': list(coat['tangent']),
                'hair_color': {'type': 'rgb', 'value': list(coat['hair'])},
                'skin_color': {'type': 'rgb', 'value': list(coat['skin'])}}, **bsdf)
    if coat.get('spread', 0.0) > 0.0:
        fur['spread'] = coat['spread']
    return {'type': 'scene',
            'integrator': {'type': 'path', 'max_depth': depth, 'rr_depth': 16},
            'sensor': {'type': 'orthographic',
                       'to_world': to_world @ mi.ScalarTransform4f().scale(
                           [VIEW_HALF, VIEW_HALF, 1.0]),
                       'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                                'rfilter': {'type': 'box'}},
                       'sampler': {'type': 'independent'}},
            'light': emitter,
            'skin': {'type': 'rectangle', 'bsdf': fur,
                     'to_world': mi.ScalarTransform4f().scale([PATCH_HALF, PATCH_HALF, 1.0])}}


def grow_patch(mi, coat, folder, seed=0):
    """Strands of ``coat`` on the patch, written under ``folder``: (curve, tangents)."""
    from fakefur_mi import strands as S
    skin = mi.load_dict({'type': 'rectangle', 'to_world': mi.ScalarTransform4f().scale(
        [PATCH_HALF, PATCH_HALF, 1.0])})
    st = S.grow(skin, coat['density'], coat['length'], coat['radius_base'],
                coat['radius_tip'], seed=seed, tangent=coat['tangent'],
                spread=coat.get('spread', 0.0))
    curve, tangents = os.path.join(folder, 'patch.txt'), os.path.join(folder, 'patch.npy')
    S.write(st, curve, tangents)
    return curve, tangents


def patch_radiance(mi, scene, spp, seed, blocks=4):
    """(mean RGB, standard error) of a render of ``scene`` (a dict): the error from the
    spread of blocks x blocks sub-squares' means (samples and strand placement both)."""
    img = np.array(mi.render(mi.load_dict(scene), spp=spp, seed=seed), np.float64)[..., :3]
    h = img.shape[0] // blocks
    means = img[:h * blocks, :h * blocks].reshape(blocks, h, blocks, h, 3).mean(axis=(1, 3))
    return img.reshape(-1, 3).mean(0), means.reshape(-1, 3).std(0, ddof=1) / blocks


def hair_visibility(mi, scene, light, rays=200000, seed=0, half=VIEW_HALF):
    """Of the hairs that rays straight down onto the patch (the view along +z) meet first,
    the fraction lit from the direction ``light`` (unit, towards the light): (as
    Mitsuba's shadow rays find it, spawned from the hit; ignoring the hit hair's own
    segment, traced on through it). The two differ where the light's path lies in the
    plane of the hair and the view: there the spawned rays meet their own curve again
    (Embree's round curves; 13-17 % of them at D A_h 8, measured), so that a path
    tracer's strands are too dark by as much. ``scene``: a loaded strand scene."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-half, half, (rays, 2))
    o = np.column_stack([q, np.full(rays, 1.0)])
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(o.T.astype(np.float32)),
                                      mi.Vector3f(0.0, 0.0, -1.0)))
    on_hair = np.array(si.is_valid()) & (np.array(si.p.z) > 1e-5)
    light = np.asarray(light, np.float64) / np.linalg.norm(light)
    d = mi.Vector3f(*[float(c) for c in light])
    spawned = ~np.array(scene.ray_test(si.spawn_ray(d)))
    own = np.array(si.prim_index)
    p = np.array(si.p).T + 1e-6 * np.array([0.0, 0.0, 1.0])
    blocked = np.zeros(rays, bool)
    alive = on_hair.copy()
    for _ in range(4):  # through the hit hair's own segment, as often as it is met
        s2 = scene.ray_intersect(mi.Ray3f(mi.Point3f(p.T.astype(np.float32)), d))
        hit = np.array(s2.is_valid()) & alive
        same = hit & (np.array(s2.prim_index) == own) & (np.array(s2.p.z) > 1e-5)
        blocked |= hit & ~same
        alive = same
        if not alive.any():
            break
        p = np.array(s2.p).T + 1e-6 * light
    return float(spawned[on_hair].mean()), float((~blocked)[on_hair].mean())
