"""Do the hybrid's two halves agree? Its strands against its fake fur, on one coat.

For each coat: the hybrid (the coat's ``hybrid``, grown by the package's loaders) with
every root the camera sees a strand (the split's hairs-per-pixel criterion set out of
reach, so w = 1 wherever the coat is seen), against the same coat as fake fur over
curved skin (what the hybrid's fake fur is), and over flat skin for comparison. Mean
rgb chromaticity and mean linear luminance over the furred pixels (the object eroded by
2), under single scattering (Goldman's coat, ``multiple_scattering`` false, against
Goldman's hair on strands, path depth 2) and multiple scattering (the coat's term
against multi-bounce ``fibre`` strands, depth 32, Russian roulette from 16). The last
rows are the hybrid before it chose its strands' hair: Goldman's hair, multi-bounce.

Targets (issue 31): chromaticity within 0.01 (largest channel), luminance within 5 %.
Coats: the furred sphere (tan and blonde), the Dachshund of speed_vs_error.py and the
third-party cow (tests/data/cow.obj, combed, no UVs), at D A_h 0.5; then the tan sphere
and the cow at D A_h 1, 4 and 10 (issue 40), against curved skin only.

Writes benchmarks/results/hybrid_colour.md.

    .venv/bin/python benchmarks/validation/hybrid_colour.py [--spp 128] [--quick]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/

import cases as B
from common import CASE_STUDY_LIGHTS, machine, set_up, write_report

HERE = os.path.dirname(os.path.abspath(__file__))
COW = os.path.join(os.path.dirname(os.path.dirname(HERE)), 'tests', 'data', 'cow.obj')
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
BLONDE = (0.77, 0.62, 0.36)
DEPTH, RR_DEPTH = 32, 16
DENSE = (2.0, 8.0, 20.0)   # the D A_h 0.5 coats' densities times these: D A_h 1, 4, 10


def sphere(mi, hair, quick, scale=1.0):
    """The furred sphere (D A_h 0.5), its density times ``scale``."""
    case = B.sphere_case(mi, 41700.0 * scale, res=(64, 64) if quick else (128, 128))
    case['scene']['ball']['bsdf']['hair_color'] = {'type': 'rgb', 'value': list(hair)}
    return case['scene'], 'ball'


def dachshund(mi, quick):
    case = B.dachshund_case(mi, res=(160, 80) if quick else (320, 160))
    return case['scene'], 'dog'


def cow(mi, quick, scale=1.0):
    """The cow of benchmarks/scenes/cow.xml, its coat as hairs 0.03 long at D A_h 0.5
    times ``scale``."""
    w, h = (80, 60) if quick else (160, 120)
    return {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 2},
            'sensor': {'type': 'perspective', 'fov': 35,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[3.2, 0.6, 0.9], target=[0, -0.05, 0], up=[0, 1, 0]),
                       'film': {'type': 'hdrfilm', 'width': w, 'height': h}},
            'cow': {'type': 'obj', 'filename': COW, 'bsdf': {
                'type': 'fakefur', 'density': 1.1e5 * scale, 'length': 0.03, 'radius_base': 1e-4,
                'radius_tip': 5e-5, 'hair_count': 0, 'tangent_space': 'comb',
                'tangent': [0, 0, -1], 'lift': 20.0,
                'hair_color': {'type': 'rgb', 'value': [0.35, 0.22, 0.12]},
                'skin_color': {'type': 'rgb', 'value': [0.9, 0.6, 0.55]}}},
            **CASE_STUDY_LIGHTS}, 'cow'


def with_coat(scene, key, depth, **options):
    d = B.coat_scene(scene, key, **options)
    d['integrator'] = {'type': 'path', 'max_depth': depth, 'rr_depth': RR_DEPTH}
    return d


def colour(img, mask):
    rgb = img[..., :3][mask]
    return (rgb / np.maximum(rgb.sum(1, keepdims=True), 1e-12)).mean(0), \
        float((rgb @ LUMINANCE).mean())


def all_strands():
    """The loaders' split with every seen root a strand (as tests/test_hybrid.py)."""
    from fakefur_mi import hybrid as H
    options = H.split_options
    H.split_options = lambda length: dict(options(length), hairs_per_pixel=1e12)
    return lambda: setattr(H, 'split_options', options)


def run(mi, name, scene, key, spp, full=True):
    """The rows of one coat; ``full`` false: the curved skin alone (the hybrid's own
    fake fur), no flat skin and no hybrid before."""
    import fakefur_mi
    from fakefur_mi import hybrid as H
    rows = []
    mask = B.object_mask(mi, scene, key, dilate=-2)
    for label, multiple, depth in (('single', False, 2), ('multiple', True, DEPTH)):
        ms = {'multiple_scattering': multiple}
        restore = all_strands()
        try:
            hybrid = fakefur_mi.load_dict(with_coat(scene, key, depth, hybrid=True, **ms))
        finally:
            restore()
        strands = [s for s in hybrid.shapes() if s.id().endswith('_strands')][0]
        ref, _ = B.timed_render(mi, hybrid, spp, 1)
        cs, ls = colour(ref, mask)
        for skin in ('curved', 'flat') if full else ('curved',):
            fake = fakefur_mi.load_dict(with_coat(scene, key, depth, curved=skin == 'curved',
                                                  **ms))
            img, _ = B.timed_render(mi, fake, spp, 2)
            cf, lf = colour(img, mask)
            rows.append((name, label, f'fake fur, {skin} skin', strands.primitive_count(),
                         int(mask.sum()), cs, cf, lf / ls))
        if multiple and full:
            # the hybrid as it was: Goldman's hair on its strands under multi-bounce
            goldman = H.strand_normalization
            H.strand_normalization = lambda ms: 'goldman'
            restore = all_strands()
            try:
                old = fakefur_mi.load_dict(with_coat(scene, key, depth, hybrid=True, **ms))
            finally:
                restore()
                H.strand_normalization = goldman
            img, _ = B.timed_render(mi, old, spp, 3)
            co, lo = colour(img, mask)
            rows.append((name, label, 'Goldman-hair strands (the hybrid before) vs fake '
                         'fur, curved', strands.primitive_count(), int(mask.sum()), co,
                         rows[-2][6], rows[-2][7] * ls / lo))
    return rows


def report(rows, spp):
    lines = ['# The hybrid\'s halves: strands against fake fur on one coat', '',
             f'{machine()}. Generated by `benchmarks/validation/hybrid_colour.py`: '
             f'{spp} spp each. Mean rgb chromaticity (r, g, b) and mean linear luminance '
             'over the furred pixels (the object eroded by 2) of the hybrid with every '
             'seen root a strand, and of the same coat as fake fur; single scattering: '
             'Goldman\'s coat against Goldman\'s hair on strands (path depth 2); multiple: '
             f'the coat\'s term against fibre strands, multi-bounce (depth {DEPTH}). '
             'Targets: chromaticity within 0.01 (the largest channel), luminance within '
             '5 %.', '',
             '| coat | scattering | against the strands | strands | pixels | strands '
             'chromaticity | fake fur chromaticity | chromaticity, largest difference | '
             'luminance, fake fur / strands | within targets |',
             '|---|---|---|---:|---:|---|---|---:|---:|---|']
    for name, label, what, count, px, cs, cf, ratio in rows:
        d = float(np.abs(cf - cs).max())
        ok = 'yes' if d < 0.01 and abs(ratio - 1) < 0.05 else 'no'
        fmt = lambda c: '(' + ', '.join(f'{x:.3f}' for x in c) + ')'  # noqa: E731
        lines.append(f'| {name} | {label} | {what} | {count:,} | {px:,} | {fmt(cs)} | '
                     f'{fmt(cf)} | {d:.4f} | {ratio:.3f} | {ok} |')
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--variant', default='llvm_ad_rgb')
    ap.add_argument('--spp', type=int, default=128)
    ap.add_argument('--quick', action='store_true', help='small images (a check, not figures)')
    args = ap.parse_args()
    mi = set_up(args.variant)
    coats = [('sphere, tan coat',) + sphere(mi, B.FIG4_HAIR, args.quick),
             ('sphere, blonde coat',) + sphere(mi, BLONDE, args.quick),
             ('Dachshund, tan coat',) + dachshund(mi, args.quick),
             ('cow (third-party mesh)',) + cow(mi, args.quick)]
    rows = []
    for name, scene, key in coats:
        rows += run(mi, name, scene, key, args.spp)
        print(rows[-1][:3], flush=True)
    # real densities (issue 40): D A_h 1, 4 and 10 on the sphere and the cow
    for scale in ((8.0,) if args.quick else DENSE):
        for name, (scene, key) in ((f'sphere, tan coat, D A_h {0.5 * scale:g}',
                                    sphere(mi, B.FIG4_HAIR, args.quick, scale)),
                                   (f'cow, D A_h {0.5 * scale:g}', cow(mi, args.quick, scale))):
            rows += run(mi, name, scene, key, args.spp, full=False)
            print(rows[-1][:3], flush=True)
    lines = report(rows, args.spp)
    if args.quick:
        print('\n'.join(lines))
    else:
        write_report('hybrid_colour.md', lines)


if __name__ == '__main__':
    main()
