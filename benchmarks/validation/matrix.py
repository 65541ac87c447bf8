"""The validation matrix: fake fur against strands grown from the same coat, on a flat
patch, from thin coats to real ones.

A square of skin under straight strands (``measure.patch_coat``: hairs 0.08 long, radii
2e-4 and 1e-4, Poisson roots), an orthographic camera face-on at its centre, so that
every pixel is interior coat (no silhouette, no curvature). Each cell is one coat, one
density D A_h, one hair direction (15, 45 or 75 degrees from the normal, azimuth 0) and
one light: the uniform white sky, or a directional light of irradiance 1 along the
hair's azimuth (45 degrees from the normal, azimuth 0: the light's and the view's paths
through the coat lie in one plane with the hair), across it (45, azimuth 90), or near
the view (10, azimuth 135). Two ratios of the mean luminance, fake fur / strands:

- single scattering: ``multiple_scattering`` false, ``path`` to depth 2, Goldman's hair
  on the strands; for the shadow at depth (the default) and for Goldman's 1 - s alpha(L)
  (``hair_shadow`` goldman);
- all bounces: fake fur as shipped against the fibre-normalised hair on the strands,
  ``path`` to depth 256 (Russian roulette from 16); the largest per-channel ratio's
  distance from 1 beside it.

Every density at every elevation and light for the tan coat (Figure 4) and a white
one; the case study's Figures 5 and 6 and a dark coat at D A_h 0.5, 4 and 15; and the
tan and white coats with the hairs spread by 20 degrees about the tangent (fakefur's
``spread``, the strands grown with the same von Mises-Fisher law) at D A_h 0.5, 2 and
4. Standard errors from the 4 x 4 sub-squares of the strand image.

Writes benchmarks/results/validation_matrix.md and validation_matrix.png.

    .venv/bin/python benchmarks/validation/matrix.py [--quick]
"""

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # benchmarks/
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(HERE)), 'tests'))  # measure

import measure as M
from common import RESULTS, machine, scratch, set_up, write_report

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def srgb(c):
    c = np.asarray(c, np.float64) / 255.0
    return tuple(np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4))


FIG4 = ((0.637597, 0.287441, 0.177888), (1.0, 0.467784, 0.533276))
COATS = {
    'tan (Figure 4)': FIG4,
    'white': ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)),
    'Figure 5': (srgb((218, 165, 32)), srgb((255, 140, 0))),
    'Figure 6': (srgb((244, 164, 96)), FIG4[1]),
    'dark': ((0.05, 0.035, 0.025), FIG4[1]),
}
FULL = ('tan (Figure 4)', 'white')      # every density
DENSITIES = (0.1, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0)
FEW = (0.5, 4.0, 15.0)                  # the other coats
ELEVATIONS = (15, 45, 75)               # the hair's angle from the normal
LIGHTS = {'sky': 'sky', 'along': (45.0, 0.0), 'across': (45.0, 90.0), 'near view': (10.0, 135.0)}
RES, SPP, FAKE_SPP, DEPTH = 32, 64, 4, 256
DENSE_SPP = 256   # all bounces at D A_h >= 4: a dense white coat's paths are long
DARK = 1e-3       # strands' single scattering below this luminance: no ratio to speak of
TARGET = 0.05
SPREAD = 20.0     # degrees: the spread column
# the spread's densities: strands that cross one another at D A_h 15 trace several times
# slower than parallel ones (the run is sized for 30 minutes on 2 cores)
SPREAD_DENSITIES = (0.5, 2.0, 4.0)


def tangent(elevation):
    t = math.radians(elevation)
    return (math.sin(t), 0.0, math.cos(t))


def cell(mi, coat, curve, tangents, light, seed, d_ah):
    """One cell's ratios: (ss depth, ss goldman, ms luminance, ms worst channel, ms se,
    strands' luminance with all bounces)."""
    from fakefur_mi import strands as S
    ss = M.patch_scene(mi, coat, 0, light, 2, RES, multiple_scattering=False)
    ms = M.patch_scene(mi, coat, 0, light, DEPTH, RES)
    real_ss, _ = M.patch_radiance(mi, S.strand_scene(ss, 'skin', curve, tangents), SPP,
                                  seed)
    real_ms, se_ms = M.patch_radiance(
        mi, S.strand_scene(ms, 'skin', curve, tangents, normalization='fibre'),
        DENSE_SPP if d_ah >= 4 else SPP, seed + 1)
    out = {}
    for kind in ('depth', 'goldman'):
        scene = M.patch_scene(mi, coat, 0, light, 2, RES, multiple_scattering=False,
                              hair_shadow=kind)
        fake, _ = M.patch_radiance(mi, scene, FAKE_SPP, seed + 2)
        out['ss_' + kind] = (fake @ LUMINANCE) / (real_ss @ LUMINANCE)
    fake_ms, _ = M.patch_radiance(mi, ms, FAKE_SPP, seed + 3)
    chans = fake_ms / np.maximum(real_ms, 1e-12)
    big = real_ms >= 0.02 * real_ms.max()   # channels the strands have (Figure 5's blue)
    out['ms'] = (fake_ms @ LUMINANCE) / (real_ms @ LUMINANCE)
    out['ms_channel'] = chans[big][np.argmax(np.abs(chans[big] - 1))]
    out['ms_se'] = (se_ms @ LUMINANCE) / (real_ms @ LUMINANCE)
    out['real'] = real_ms @ LUMINANCE
    out['real_ss'] = real_ss @ LUMINANCE
    return out


def self_hits(mi, coat, curve, tangents, light):
    """1 - (lit as Mitsuba's shadow rays find it) / (lit, the hit hair's own segment
    passed through), for the hairs the view meets first (measure.hair_visibility):
    how much too dark the strands' single scattering is from their curves' self-hits."""
    from fakefur_mi import strands as S
    if light == 'sky':
        return float('nan')
    scene = mi.load_dict(S.strand_scene(M.patch_scene(mi, coat, 0, 'sky', 2, 8), 'skin',
                                        curve, tangents))
    th, ph = (math.radians(a) for a in light)
    spawned, lit = M.hair_visibility(mi, scene, (math.sin(th) * math.cos(ph),
                                                 math.sin(th) * math.sin(ph), math.cos(th)))
    return 1.0 - spawned / max(lit, 1e-9)


def plan(quick):
    if quick:
        return [('tan (Figure 4)', d, 45, s) for d in (0.5, 4.0) for s in (0.0, SPREAD)]
    jobs = [(c, d, e, 0.0) for c in FULL for d in DENSITIES for e in ELEVATIONS]
    jobs += [(c, d, e, 0.0) for c in COATS if c not in FULL for d in FEW for e in ELEVATIONS]
    jobs += [(c, d, e, SPREAD) for c in FULL for d in SPREAD_DENSITIES for e in ELEVATIONS]
    # one growth of strands per geometry
    return sorted(jobs, key=lambda j: (j[1], j[2], j[3]))


def plot(rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True, sharey='row')
    for col, elev in enumerate(ELEVATIONS):
        for row, (key, label) in enumerate((('ss_depth', 'single scattering'),
                                            ('ms', 'all bounces'))):
            ax = axes[row, col]
            for coat, style in (('tan (Figure 4)', '-'), ('white', ':')):
                for light, colour in zip(LIGHTS, ('k', 'C0', 'C1', 'C3')):
                    for spread in (0.0, SPREAD):
                        pts = [(r['d_ah'], r[key]) for r in rows if r['coat'] == coat
                               and r['elevation'] == elev and r['light'] == light
                               and r['spread'] == spread and r['real_ss'] >= DARK]
                        if pts:
                            x, y = zip(*pts)
                            ax.plot(x, y, style if not spread else 'none', color=colour,
                                    marker='o' if not spread else 'x', ms=3 if not spread
                                    else 5, label=f'{coat.split()[0]}, {light}'
                                    + (f', spread {spread:g}' if spread else ''))
            if row == 0:
                pts = [(r['d_ah'], r['ss_goldman']) for r in rows if r['coat'] ==
                       'tan (Figure 4)' and r['elevation'] == elev and r['light'] == 'sky']
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, '--', color='grey', label='tan, sky: Goldman\'s shadow')
            ax.axhspan(1 - TARGET, 1 + TARGET, color='g', alpha=0.12)
            ax.axhline(1.0, color='g', lw=0.8)
            ax.set_xscale('log')
            ax.set_title(f'hair {elev} deg from N: {label}', fontsize=9)
            if col == 0:
                ax.set_ylabel('fake fur / strands, luminance')
            if row == 1:
                ax.set_xlabel('D A_h')
    axes[0, 0].legend(fontsize=6, ncol=2)
    for ax in axes[1]:
        ax.set_ylim(0.3, 2.5)
    for ax in axes[0]:
        ax.set_ylim(0.2, 2.2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def report(rows, quick, seconds):
    lines = ['# The validation matrix: fake fur against strands on a flat patch', '',
             f'{machine()}. Generated by `benchmarks/validation/matrix.py`'
             f'{" --quick" if quick else ""} in {seconds / 60:.1f} min. A flat square of '
             'skin under strands grown from the coat (hairs 0.08 long, radii 2e-4 and '
             f'1e-4), an orthographic camera face-on at its centre, {RES}x{RES} pixels; '
             f'strands at {SPP} spp, fake fur at {FAKE_SPP}. Hair at 15, 45 or 75 degrees '
             'from the normal (azimuth 0); lights: the uniform sky, and directional '
             'lights along the hair\'s azimuth (45, 0), across it (45, 90) and near the '
             'view (10, 135). Ratios of the mean luminance, fake fur / strands. Single '
             'scattering: depth 2, Goldman\'s hair on the strands, the shadow at depth '
             '(the default) and Goldman\'s `hair_shadow` goldman. All bounces: fake fur '
             f'as shipped against fibre strands to depth {DEPTH}, with the channel '
             'furthest from 1 and the strands\' standard error (4 x 4 sub-squares). '
             f'Cells outside +-{100 * TARGET:.0f} % are marked *. All bounces at D A_h >= 4 '
             f'with {DENSE_SPP} spp for the strands. "Self-hits": the share of the lit '
             'hairs the view meets first whose shadow ray Mitsuba\'s curves stop on the '
             'hair itself (`measure.hair_visibility`): the strands\' single scattering is '
             'that much too dark, in the plane of the hair and the view. Where the '
             f'strands\' single scattering is below {DARK:g} (the light along the hair: '
             'it lights no hair and reaches no visible skin) the ratios are left out '
             f'(-) and not counted. "Spread": the hairs spread by {SPREAD:g} degrees about '
             'the tangent, in fake fur and in the strands.', '',
             '| coat | D A_h | hair | spread | light | strands, single | single: depth | '
             'single: Goldman | self-hits | all bounces | worst channel | se |',
             '|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|']

    def mark(v):
        return f'{v:.3f}' + ('*' if abs(v - 1) > TARGET else '')
    for r in rows:
        hits = '-' if math.isnan(r['self_hits']) else f'{100 * r["self_hits"]:.1f} %'
        if r['real_ss'] < DARK:
            lines.append(f'| {r["coat"]} | {r["d_ah"]} | {r["elevation"]} | {r["spread"]:g} '
                         f'| {r["light"]} | {r["real_ss"]:.5f} | - | - | {hits} | - | - | - |')
            continue
        lines.append(f'| {r["coat"]} | {r["d_ah"]} | {r["elevation"]} | {r["spread"]:g} | '
                     f'{r["light"]} | {r["real_ss"]:.4f} | {mark(r["ss_depth"])} | {mark(r["ss_goldman"])} | '
                     f'{hits} | {mark(r["ms"])} | {mark(r["ms_channel"])} | {r["ms_se"]:.3f} |')
    rows = [r for r in rows if r['real_ss'] >= DARK]
    lines += ['', 'Summary: the share of cells within +-5 % and the range of the ratios, by '
              'density band; "off the plane": without the cells whose strands lose more '
              'than 2 % to self-hits.', '',
              '| D A_h | cells | single, depth: within | range | single, Goldman: within | '
              'range | all bounces: within | range |', '|---|---:|---:|---|---:|---|---:|---|']
    for (lo, hi), off, spread in (((0, 1.01), False, 0), ((1.5, 4.5), False, 0),
                                  ((7, 16), False, 0), ((0, 1.01), True, 0),
                                  ((1.5, 4.5), True, 0), ((7, 16), True, 0),
                                  ((0, 1.01), False, SPREAD), ((1.5, 4.5), False, SPREAD),
                                  ((7, 16), False, SPREAD)):
        band = [r for r in rows if lo <= r['d_ah'] <= hi and r['spread'] == spread
                and not (off and r['self_hits'] > 0.02)]
        if not band:
            continue
        cells = [f'{lo:g}-{hi:g}'.replace('1.01', '1').replace('4.5', '4').replace('16', '15')
                 + (', off the plane' if off else '')
                 + (f', spread {spread:g}' if spread else ''), str(len(band))]
        for key in ('ss_depth', 'ss_goldman', 'ms'):
            v = np.array([r[key] for r in band])
            cells += [f'{np.mean(np.abs(v - 1) <= TARGET) * 100:.0f} %',
                      f'{v.min():.2f}-{v.max():.2f}']
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines += ['', '![fake fur / strands against D A_h](validation_matrix.png)']
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='two cells of the tan coat')
    args = ap.parse_args()
    mi = set_up('llvm_ad_rgb')
    rows = []
    start = time.time()
    with scratch('validation_matrix') as folder:
        grown, hits = {}, {}
        for i, (name, d_ah, elev, spread) in enumerate(plan(args.quick)):
            key = (d_ah, elev, spread)
            geometry = M.patch_coat(d_ah, *FIG4, tangent=tangent(elev), spread=spread)
            if key not in grown:
                grown = {key: M.grow_patch(mi, geometry, folder)}
                hits = {light: self_hits(mi, geometry, *grown[key], direction)
                        for light, direction in LIGHTS.items()}
            curve, tangents = grown[key]
            hair, skin = COATS[name]
            coat = dict(geometry, hair=hair, skin=skin)
            for light, direction in LIGHTS.items():
                if args.quick and light == 'near view':
                    continue
                r = cell(mi, coat, curve, tangents, direction, 10 * i, d_ah)
                rows.append(dict(r, coat=name, d_ah=d_ah, elevation=elev, light=light,
                                 spread=spread, self_hits=hits[light]))
                print(name, d_ah, elev, spread, light, {k: round(float(v), 3) for k, v in r.items()},
                      file=sys.stderr, flush=True)
    rows.sort(key=lambda r: (r['spread'], list(COATS).index(r['coat']), r['d_ah'],
                             r['elevation'], list(LIGHTS).index(r['light'])))
    stem = 'validation_matrix' + ('_quick' if args.quick else '')
    if not args.quick:
        plot(rows, os.path.join(RESULTS, stem + '.png'))
    write_report(stem + '.md', report(rows, args.quick, time.time() - start))


if __name__ == '__main__':
    main()
