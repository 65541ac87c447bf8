"""The benchmarks' shared cases: the furred sphere and the Dachshund, the strands grown
from their coats, the scenes of each method, the masks and the error functions.

speed_vs_error.py, multibounce.py, fit_to_strands.py and the validation and
investigation scripts compare fake fur with strands on these same cases.
"""

import math
import os
import time

import numpy as np

from common import sphere_scene
from fakefur_mi.shells import own_key

FIG4_HAIR = (0.637597, 0.287441, 0.177888)
STRAND_BYTES = 2 * 4 * 4 + 3 * 4  # two control points (x, y, z, r) and a tangent
FIG4_SKIN = (1.0, 0.467784, 0.533276)


def fur_bsdf(density, length, rb, rt, tangent, world):
    b = {'type': 'fakefur', 'density': density, 'length': length, 'radius_base': rb,
         'radius_tip': rt, 'hair_count': 0,
         'hair_color': {'type': 'rgb', 'value': list(FIG4_HAIR)},
         'skin_color': {'type': 'rgb', 'value': list(FIG4_SKIN)}}
    if world:
        b.update(tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'}, tangent_space='world')
    else:
        b['tangent'] = list(tangent)
    return b


def sphere_case(mi, density, distance=4.5, res=(256, 256), coat=None):
    coat = coat or dict(length=0.08, rb=1e-4, rt=5e-5)
    bsdf = fur_bsdf(density, coat['length'], coat['rb'], coat['rt'], (1, 1, 3), False)
    # seen from -y, up +z: the view centre is on the equator, away from the poles
    scene = sphere_scene(bsdf, res, origin=(0, -distance, 0), up=(0, 0, 1), max_depth=2)
    return {'name': 'sphere', 'scene': scene, 'key': 'ball', 'coat': coat,
            'density': density, 'tangent': (1, 1, 3)}


def dachshund_case(mi, density=2740.0, res=(320, 160)):
    from fakefur_mi.scenes import dachshund
    coat = dict(length=0.3, rb=4e-4, rt=2e-4)
    scene = dachshund.make_scene('fig4')
    scene['dog']['bsdf'] = fur_bsdf(density, coat['length'], coat['rb'], coat['rt'], None,
                                    True)
    scene['sensor']['film']['width'], scene['sensor']['film']['height'] = res
    scene['integrator'] = {'type': 'path', 'max_depth': 2}  # single scattering, as fake fur
    return {'name': 'dachshund', 'scene': scene, 'key': 'dog', 'coat': coat,
            'density': density, 'tangent': None}


def single(case):
    """The case with Goldman's single scattering (multiple_scattering false): this
    script's comparisons are against single-scattering strands (path depth 2)."""
    case['scene'][case['key']]['bsdf']['multiple_scattering'] = False
    return case


def hairs_per_pixel(mi, case, scene):
    """Roots per pixel footprint, at the image centre, for a surface facing the camera."""
    sensor = scene.sensors()[0]
    params = mi.traverse(sensor)
    width = params['film.size'][0]
    fov = math.radians(params['x_fov'][0] if hasattr(params['x_fov'], '__getitem__')
                       else params['x_fov'])
    m = np.array(params['to_world'].matrix).reshape(4, 4)
    origin = m[:3, 3]
    dist = np.linalg.norm(origin) if case['name'] == 'sphere' else 45.0
    dist -= 1.0 if case['name'] == 'sphere' else 2.4
    px = 2 * dist * math.tan(fov / 2) / width
    return case['density'] * px * px


def multi_bounce(case, depth=32, rr_depth=16):
    """The case with all bounces: fake fur with its multiple-scattering term (the
    default), ``path`` to ``depth`` (Russian roulette from ``rr_depth``), and its strands
    (``grow``) shaded by the fibre-normalised hair, which conserves energy."""
    case['scene']['integrator'] = {'type': 'path', 'max_depth': depth, 'rr_depth': rr_depth}
    case['normalization'] = 'fibre'
    return case


def grow(mi, case, workdir, seed=0):
    from fakefur_mi import strands as S
    scene = case['scene']
    shape = dict(scene[case['key']])
    shape.pop('bsdf')
    mesh = mi.load_dict(shape)
    c = case['coat']
    if case['tangent'] is None:
        st = S.grow(mesh, case['density'], c['length'], c['rb'], c['rt'], seed=seed)
    else:
        st = S.grow(mesh, case['density'], c['length'], c['rb'], c['rt'], seed=seed,
                    tangent=case['tangent'])
    curve = os.path.join(workdir, f'{case["name"]}_strands.txt')
    tang = os.path.join(workdir, f'{case["name"]}_tangents.npy')
    t0 = time.perf_counter()
    S.write(st, curve, tang)
    return st, S.strand_scene(scene, case['key'], curve, tang, normalization=case.get(
        'normalization', 'goldman')), time.perf_counter() - t0


def primary_hits(mi, sensor, shape):
    """The first hit of each pixel centre's camera ray on ``shape`` (a dict or a loaded
    shape) alone: (surface interactions, film height, film width)."""
    key = own_key(shape, 'shape') if not isinstance(shape, dict) else 'shape'
    s = mi.load_dict({'type': 'scene', 'sensor': sensor, key: shape})
    sens = s.sensors()[0]
    w, h = mi.traverse(sens)['film.size']
    ys, xs = np.mgrid[0:h, 0:w]
    uv = mi.Point2f(((xs.ravel() + 0.5) / w).astype(np.float32),
                    ((ys.ravel() + 0.5) / h).astype(np.float32))
    ray, _ = sens.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5, 0.5))
    import drjit as dr
    si = s.ray_intersect(ray)
    dr.eval(si)  # before the scene goes: the trace is lazy
    return si, h, w


def grown(m, dilate):
    """Mask m dilated by ``dilate`` pixels (eroded for ``dilate`` < 0)."""
    grow_, op = (dilate, np.logical_or) if dilate >= 0 else (-dilate, np.logical_and)
    for _ in range(grow_):
        m = op.reduce([m, np.roll(m, 1, 0), np.roll(m, -1, 0), np.roll(m, 1, 1),
                       np.roll(m, -1, 1)])
    return m


def object_mask(mi, scene_dict, key, dilate=2):
    """Pixels whose centre sees the furred object, dilated by ``dilate`` pixels to take
    in the coat's edge (or eroded, for ``dilate`` < 0: the interior)."""
    si, h, w = primary_hits(mi, scene_dict['sensor'],
                            dict(scene_dict[key], bsdf={'type': 'diffuse'}))
    return grown(np.array(si.is_valid()).reshape(h, w), dilate)


def shape_mask(mi, sensor, shape, dilate=0):
    """object_mask for a shape object (the layer's shell)."""
    si, h, w = primary_hits(mi, sensor, shape)
    return grown(np.array(si.is_valid()).reshape(h, w), dilate)


def coat_scene(scene, key, **options):
    """``scene`` with its coat's options (``shell``, ``curved``) set."""
    d = dict(scene)
    d[key] = dict(d[key])
    d[key]['bsdf'] = dict(d[key]['bsdf'], **options)
    return d


def curved_scene(case):
    """The case's scene over curved skin (the coat's ``curved`` option)."""
    return coat_scene(case['scene'], case['key'], curved=True)


def layer_scene(case):
    """The case's scene with the fur layer (the coat's ``shell`` option), over curved
    skin."""
    return coat_scene(case['scene'], case['key'], shell=True, curved=True)


def hybrid(mi, case, workdir):
    """The hybrid over curved skin: (scene, kept roots)."""
    import fakefur_mi
    from fakefur_mi import hybrid as H
    hybrid_dict, kept = H.hybrid_scene(curved_scene(case), case['key'], workdir,
                                         tangent=case['tangent'])
    return fakefur_mi.load_dict(hybrid_dict), kept


def silhouette_band(mi, case, layer):
    """Pixels from a layer height outside the skin's outline (the shell's outline,
    dilated by one pixel) to a layer height inside it (the skin eroded by that many
    pixels, at least 2)."""
    from fakefur_mi import hybrid as H
    shell = next(s for s in layer.shapes() if s.id().endswith('_shell'))
    skin = next(s for s in layer.shapes() if s.id() == case['key'])
    cam = H.Camera.from_dict(case['scene']['sensor'])
    centre = 0.5 * (np.array(skin.bbox().min) + np.array(skin.bbox().max))
    dist = float(np.dot(centre - np.array(cam.origin), np.array(cam.forward)))
    c = case['coat']
    t = np.asarray(case['tangent'] or (0, 0, 1), float)
    h = c['length'] * max(t[2] / np.linalg.norm(t), 0.05) if case['tangent'] else \
        np.linalg.norm(np.array(shell.bbox().max) - np.array(skin.bbox().max))
    k = max(2, int(math.ceil(h / cam.pixel_size(dist))))
    outer = shape_mask(mi, case['scene']['sensor'], shell, dilate=1)
    inner = object_mask(mi, case['scene'], case['key'], dilate=-k)
    return outer & ~inner, k


def timed_render(mi, scene, spp, seed):
    import drjit as dr
    t0 = time.perf_counter()
    img = mi.render(scene, spp=spp, seed=seed)
    dr.eval(img)
    img = np.array(img, dtype=np.float64)[..., :3]
    return img, time.perf_counter() - t0


def errors(img, ref, mask):
    from fakefur_mi import metrics
    return {'rel_mse': metrics.rel_mse(img, ref, mask), 'ciede2000': metrics.ciede2000(
        img, ref, mask), 'flip': metrics.flip(img, ref, mask)}


def time_to_reach(times, errs, target):
    """Interpolated (log-log) time at which a decreasing error curve reaches target."""
    t, e = np.asarray(times), np.asarray(errs)
    below = np.nonzero(e <= target)[0]
    if len(below) == 0:
        # extrapolate with the slope of the last two points
        k = math.log(e[-1] / e[-2]) / math.log(t[-1] / t[-2])
        if k >= 0:
            return float('inf'), True
        return float(t[-1] * (target / e[-1]) ** (1 / k)), True
    i = below[0]
    if i == 0:
        return float(t[0]), False
    k = math.log(e[i] / e[i - 1]) / math.log(t[i] / t[i - 1])
    return float(t[i - 1] * (target / e[i - 1]) ** (1 / k)), False
