"""Why curved skin: fake fur's interior brightness and opacity against strands.

On the sphere and the Dachshund of speed_vs_error.py (single scattering), three
measurements of Goldman's flat skin and of curved skin (the coat's ``curved``):

1. Mean linear luminance over the interior (the object eroded by 3 pixels) as a ratio
   to strands grown from the same parameters, for the whole coat, the hair alone (skin
   black) and the skin alone (hair black); 256 spp each.
2. On the Dachshund, alpha(E): the fraction of camera rays (4 M) that meet a strand
   before the skin, by E.z at the skin point, against the coat's mean alpha(E) there.
3. On the Dachshund, the light side: from 600,000 of those skin points, rays towards
   the key light and cosine-distributed rays; the fraction that no strand stops (where
   the body does not), by L.z, against the coat's mean 1 - alpha(L).

Writes benchmarks/results/curved_skin.md.

    .venv/bin/python benchmarks/validation/curved_skin.py [--variant llvm_ad_rgb]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/

import cases as B
from common import machine, scratch, write_report

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
SPP = 256
BINS = ((0.0, 0.2), (0.2, 0.4), (0.4, 0.7), (0.7, 1.01))


def brightness(mi, case, workdir):
    """[(term, flat / strands, curved / strands)] over the interior."""
    import fakefur_mi
    out = []
    for term in ('whole coat', 'hair alone', 'skin alone'):
        scene = B.coat_scene(case['scene'], case['key'])
        coat = scene[case['key']]['bsdf']
        if term == 'hair alone':
            coat['skin_color'] = {'type': 'rgb', 'value': [0.0, 0.0, 0.0]}
        elif term == 'skin alone':
            coat['kd'], coat['ks'] = 0.0, 0.0
        c = dict(case, scene=scene)
        _, strands, _ = B.grow(mi, c, workdir)
        ref, _ = B.timed_render(mi, mi.load_dict(strands), SPP, 1)
        flat, _ = B.timed_render(mi, mi.load_dict(scene), SPP, 2)
        curved, _ = B.timed_render(mi, fakefur_mi.load_dict(B.curved_scene(c)), SPP, 3)
        inner = B.object_mask(mi, scene, case['key'], dilate=-3)
        r = (ref @ LUMINANCE)[inner].mean()
        out.append((term, (flat @ LUMINANCE)[inner].mean() / r,
                    (curved @ LUMINANCE)[inner].mean() / r))
    return out


def opacity(mi, case, workdir):
    """alpha(E) and 1 - alpha(L) rows on the Dachshund (see the module's doc)."""
    import drjit as dr
    import fakefur_mi
    from fakefur_mi.model import coat as coat_model
    from fakefur_mi.scenes import dachshund
    scene = B.curved_scene(case)
    scene[case['key']]['bsdf']['hair_count'] = 0
    loaded = fakefur_mi.load_dict(scene)
    dog = next(s for s in loaded.shapes() if s.id() == case['key'])
    coat = dog.bsdf()
    _, strands, _ = B.grow(mi, case, workdir)
    hairs = mi.load_dict({'type': 'scene', 'c': strands[case['key'] + '_strands'],
                          'dog': dog})
    skin = mi.load_dict({'type': 'scene', 'dog': dog})
    rng = np.random.default_rng(0)
    u = rng.random((2, 4_000_000)).astype(np.float32)
    ray, _ = loaded.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(u), mi.Point2f(0.5, 0.5))
    si = skin.ray_intersect(ray)
    t_skin, t_all = np.array(si.t), np.array(hairs.ray_intersect(ray).t)
    valid = np.isfinite(t_skin) & (t_skin < 1e30)
    hit = t_all < t_skin * (1 - 1e-6)

    def alphas(si_, v):
        p = coat.fur_params(si_, si_.is_valid())
        curved = np.array(coat_model.fur_opacity(v, p))
        p.curvature = None
        return curved, np.array(coat_model.fur_opacity(v, p))

    view = []
    a_c, a_f = alphas(si, si.wi)
    ez = np.array(si.wi.z)
    for lo, hi in BINS:
        m = valid & (ez >= lo) & (ez < hi)
        view.append((lo, hi, int(m.sum()), hit[m].mean(), a_c[m].mean(), a_f[m].mean()))
    idx = np.nonzero(valid)[0][:600_000].astype(np.uint32)
    si1 = dr.gather(type(si), si, mi.UInt32(idx))
    key = np.asarray(dachshund.KEY_FROM, np.float64)
    key /= np.linalg.norm(key)
    light = []
    for name in ('key light', 'cosine'):
        if name == 'key light':
            d = mi.Vector3f(*[float(c) for c in key])
            l_loc = si1.to_local(d)
        else:
            l_loc = mi.warp.square_to_cosine_hemisphere(
                mi.Point2f(rng.random((2, len(idx))).astype(np.float32)))
            d = si1.to_world(l_loc)
        r1 = si1.spawn_ray(d)
        t_body = np.array(skin.ray_intersect(r1).t)
        t_hair = np.array(hairs.ray_intersect(r1).t)
        free = ~(np.isfinite(t_body) & (t_body < 1e30))
        blocked = np.isfinite(t_hair) & (t_hair < 1e30)
        lz = np.array(l_loc.z)
        a_c, a_f = alphas(si1, l_loc)
        for lo, hi in BINS:
            m = free & (lz > lo) & (lz <= hi)
            light.append((name, lo, hi, int(m.sum()), 1 - blocked[m].mean(),
                          1 - a_c[m].mean(), 1 - a_f[m].mean()))
    return view, light


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--variant', default=None)
    args = ap.parse_args()
    import mitsuba as mi
    from fakefur_mi.scene import set_variant
    set_variant(args.variant)
    with scratch('curved_strands') as workdir:
        lines = report(mi, workdir)
    write_report('curved_skin.md', lines)


def report(mi, workdir):
    cases = {'sphere': B.single(B.sphere_case(mi, 41700.0, res=(128, 128))),
             'dachshund': B.single(B.dachshund_case(mi))}
    lines = ['# Why curved skin: fake fur against strands', '',
             f'Machine: {machine()}. Generated by '
             f'`benchmarks/validation/curved_skin.py` (single scattering; '
             f'{SPP} spp).', '',
             'Mean linear luminance over the interior (the object eroded by 3 px), as a '
             'ratio to strands grown from the same parameters:', '',
             '| case | term | flat skin / strands | curved skin / strands |',
             '|---|---|---:|---:|']
    for name, case in cases.items():
        for term, flat, curved in brightness(mi, case, workdir):
            lines.append(f'| {name} | {term} | {flat:.3f} | {curved:.3f} |')
    view, light = opacity(mi, cases['dachshund'], workdir)
    lines += ['', 'The Dachshund, alpha(E): camera rays that meet a strand before the skin, '
              'by E.z at the skin point, against the coat\'s mean alpha(E):', '',
              '| E.z | rays | strands | curved skin | flat skin |', '|---|---:|---:|---:|---:|']
    for lo, hi, n, s, c, f in view:
        lines.append(f'| {lo:.1f}-{min(hi, 1):.1f} | {n:,} | {s:.4f} | {c:.4f} | {f:.4f} |')
    lines += ['', 'The Dachshund, the light side: rays from those skin points that no strand '
              'stops (where the body does not), by L.z, against the coat\'s mean '
              '1 - alpha(L):', '',
              '| rays | L.z | rays | strands | curved skin | flat skin |',
              '|---|---|---:|---:|---:|---:|']
    for name, lo, hi, n, s, c, f in light:
        lines.append(f'| {name} | {lo:.1f}-{min(hi, 1):.1f} | {n:,} | {s:.4f} | {c:.4f} | '
                     f'{f:.4f} |')
    return lines


if __name__ == '__main__':
    main()
