"""Fit fake fur to real fur: kd, ks, exponent, shadow and density against strand renders.

On the furred sphere and the Dachshund of speed_vs_error.py, converged renders of
explicit strands (fakefur_strand) are made for two views and two lights. The
fake coat's kd, ks, exponent, shadow and density are fitted (fakefur_mi.fit) to
the strands in one view and light (A/A) only; the script reports mean CIEDE2000
(over the object and away from its silhouette) and relative MSE of fake fur
against the strands for every view and light, before and after the fit, so that
the fit is seen to generalise rather than to memorise one image.

``--reference single`` (the default): MODEL.md's hair on the strands and both
sides single scattering (depth 2), fake fur with ``multiple_scattering`` false;
writes benchmarks/results/fit_to_strands.md and .png. ``--reference fibre``: the
fibre-normalised hair, strands to depth 32 (Russian roulette from 16), against fake
fur's default (multiple scattering) at depth 3 (the sphere is convex; the
Dachshund's floor bounces once); writes fit_to_strands_fibre.md and .png.
``--reference hair``: the same with Mitsuba's ``hair`` BSDF on the strands
(fit_to_strands_hair.md and .png).

    .venv/bin/python benchmarks/fit_to_strands.py [--quick] [--reference single|fibre|hair]
"""

import argparse
import os
import platform
import time

import numpy as np

from common import RESULTS as OUT, save_report

PARAMS = ['kd', 'ks', 'exponent', 'shadow', 'density']


def conditions(mi, name):
    """{(view, light): (sensor to_world, key light direction of travel)}."""
    T = mi.ScalarTransform4f
    if name == 'sphere':
        views = {'A': T().look_at(origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                 'B': T().look_at(origin=[3.2, -3.2, 0.8], target=[0, 0, 0], up=[0, 0, 1])}
        lights = {'A': [1.0, -1.0, -1.0], 'B': [-1.0, 0.3, -0.4]}
    else:
        views = {'A': T().look_at(origin=[1, 1, -45], target=[0, 0, 0], up=[0, 1, 0]),
                 'B': T().look_at(origin=[28, 14, -32], target=[0, 0, 0], up=[0, 1, 0])}
        lights = {'A': [1.0, -1.0, 1.0], 'B': [-1.0, -0.5, 0.6]}
    return {(v, l): (views[v], lights[l]) for v in views for l in lights}


def copy_dict(d):
    """A copy of a nested dict scene (transforms are shared, not copied)."""
    return {k: copy_dict(v) if isinstance(v, dict) else v for k, v in d.items()}


def with_condition(scene_dict, view, light):
    d = copy_dict(scene_dict)
    d['sensor']['to_world'] = view
    d['key']['direction'] = light
    return d


def fake_with(scene_dict, key, values):
    d = copy_dict(scene_dict)
    d[key]['bsdf'].update({k: float(v) for k, v in values.items()})
    return d


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--reference', choices=('single', 'fibre', 'hair'), default='single')
    args = ap.parse_args()
    fibre = args.reference != 'single'   # the multi-bounce references
    stem = 'fit_to_strands' + ('' if not fibre else '_' + args.reference)
    import mitsuba as mi
    from fakefur_mi import metrics
    from fakefur_mi.images import tonemap
    from fakefur_mi.scene import set_variant
    from fakefur_mi.fit import FitOptions, fit_scene
    import cases as B
    variant = set_variant('llvm_ad_rgb')
    os.makedirs(OUT, exist_ok=True)
    work = os.path.join(OUT, 'fit_strands')
    os.makedirs(work, exist_ok=True)
    ref_spp = 256 if args.quick else 1024
    iters = 60 if args.quick else 150
    cases = {'sphere': B.sphere_case(mi, 41700.0, res=(96, 96)),
             'dachshund': B.dachshund_case(mi, res=(240, 120))}
    hair = {'fibre': 'the fibre-normalised hair', 'hair': "Mitsuba's hair BSDF"}.get(
        args.reference)
    what = (f'multi-bounce strands with {hair} (depth 32), fake fur with multiple '
            'scattering (depth 3)' if fibre else 'single scattering on both sides (depth 2)')
    lines = ['# Fake fur fitted to real fur' + (': multi-bounce' if fibre else ''), '',
             f'Machine: {platform.machine()}, {os.cpu_count()} cores; {variant}. {what}. '
             f'Strand references at {ref_spp} spp; fit on view A, light A ({iters} Adam '
             f'iterations, 8 spp, relative L2); parameters {", ".join(PARAMS)}. Errors over '
             'the furred object, and away from its silhouette (the object eroded by 3 '
             'pixels).', '']
    panels = []
    for name, case in cases.items():
        if fibre:
            case['scene']['integrator'] = {'type': 'path', 'max_depth': 3}
            case['scene'][case['key']]['bsdf'].pop('multiple_scattering', None)
        else:
            case['scene'][case['key']]['bsdf']['multiple_scattering'] = False
        st, strand_dict, _ = B.grow(mi, case, work)
        if fibre:
            from fakefur_mi import strands as S
            sd = strand_dict[case['key'] + '_strands']['bsdf']
            kind = ({'bsdf': 'hair'} if args.reference == 'hair'
                    else {'normalization': 'fibre'})
            strand_dict = S.strand_scene(case['scene'], case['key'],
                                         strand_dict[case['key'] + '_strands']['filename'],
                                         sd['tangents'], **kind)
            strand_dict['integrator'] = {'type': 'path', 'max_depth': 32, 'rr_depth': 16}
        cond = conditions(mi, name)
        refs, masks, inner = {}, {}, {}
        t0 = time.perf_counter()
        for c, (view, light) in cond.items():
            refs[c] = np.array(mi.render(mi.load_dict(with_condition(strand_dict, view, light)),
                                         spp=ref_spp, seed=11))[..., :3]
            masks[c] = B.object_mask(mi, with_condition(case['scene'], view, light), case['key'])
            inner[c] = B.object_mask(mi, with_condition(case['scene'], view, light),
                                     case['key'], dilate=-3)
        t_refs = time.perf_counter() - t0
        train = ('A', 'A')
        fake_dict = case['scene']
        scene = mi.load_dict(with_condition(fake_dict, *cond[train]))
        r = fit_scene(scene, refs[train], PARAMS,
                      FitOptions(iters=iters, spp=8, lr=0.05, progress=False))
        fitted = {n: float(np.asarray(r.values[k]).ravel()[0]) for n, k in r.keys}
        start = {n: fake_dict[case['key']]['bsdf'].get(n, d) for n, d in
                 (('kd', 0.5), ('ks', 0.5), ('exponent', 20.0), ('shadow', 0.5),
                  ('density', case['density']))}
        lines += [f'## {name}', '',
                  f'{len(st):,} strands; four references in {t_refs:.0f} s; fit in '
                  f'{r.seconds:.1f} s, loss {r.losses[0]:.4g} -> {r.losses[-1]:.4g}.', '',
                  '| parameter | start | fitted |', '|---|---:|---:|']
        lines += [f'| {n} | {start[n]:.4g} | {fitted[n]:.4g} |' for n in PARAMS]
        lines += ['', '| view, light | CIEDE2000 before | after | interior before | after '
                  '| rel. MSE before | after |', '|---|---:|---:|---:|---:|---:|---:|']
        row = []
        for c, (view, light) in cond.items():
            out = {}
            for label, values in (('before', {}), ('after', fitted)):
                d = with_condition(fake_with(fake_dict, case['key'], values), view, light)
                img = np.array(mi.render(mi.load_dict(d), spp=256, seed=3))[..., :3]
                out[label] = (metrics.ciede2000(img, refs[c], masks[c]),
                              metrics.rel_mse(img, refs[c], masks[c]), img,
                              metrics.ciede2000(img, refs[c], inner[c]))
            tag = f'{c[0]}, {c[1]}' + (' (fitted)' if c == train else '')
            lines.append(f'| {tag} | {out["before"][0]:.2f} | {out["after"][0]:.2f} | '
                         f'{out["before"][3]:.2f} | {out["after"][3]:.2f} | '
                         f'{out["before"][1]:.4f} | {out["after"][1]:.4f} |')
            row.append(np.concatenate([tonemap(refs[c]), tonemap(out['before'][2]),
                                       tonemap(out['after'][2])], axis=0))
        lines.append('')
        panels.append((name, row))
    for f in os.listdir(work):
        os.remove(os.path.join(work, f))
    os.rmdir(work)
    save_report(os.path.join(OUT, stem + '.md'), lines)
    from fakefur_mi.images import hstack, label_image, vstack, write_png
    blocks = [label_image(hstack(row), [name]) for name, row in panels]
    w = max(b.shape[1] for b in blocks)
    blocks = [np.pad(b, ((0, 0), (0, w - b.shape[1]), (0, 0)), constant_values=255)
              for b in blocks]
    write_png(os.path.join(OUT, stem + '.png'), label_image(vstack(blocks), [
        'columns (view, light): A/A (fitted), A/B, B/A, B/B; rows: strands, fake fur '
        'before the fit, after']))
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
