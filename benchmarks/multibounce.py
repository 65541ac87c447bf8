"""Fake fur against physically based multi-bounce strands: floors, equal-quality time,
memory.

The cases of speed_vs_error.py (the furred sphere and the Dachshund, Figure 4's tan
coat) and a light coat (a blonde sphere), each with strands grown once from the
coat's parameters. Three references per case:

- single scattering, as before: MODEL.md's hair on the strands (``goldman``), path
  depth 2, against fake fur with ``multiple_scattering`` false;
- multi-bounce, fibre: the fibre-normalised reference hair (``normalization`` fibre,
  energy conserving), all bounces to depth 32 (Russian roulette from 16), against
  fake fur's default (multiple scattering) at the same depth;
- multi-bounce, Mitsuba's ``hair`` BSDF (Chiang et al. 2016, absorption from the hair
  colour), against the same fake fur.

For each: converged fake fur (256 spp) against the converged reference, mean CIEDE2000
and relative MSE over the object and away from its silhouette (eroded by 3 pixels);
the error of strands at 64 spp and the time fake fur needs to reach it, as a ratio;
the time each needs at equal error at fake fur's floor; and the bytes of strand
geometry (fake fur adds none). Render times come from fresh processes, one a scene
(``--child``, common.render_times: a warm-up render and the median of 3 at each sample
count), alternating, medians of ROUNDS rounds: a process that holds both scenes traces
each one's plugins into the other's renders. The images come from the main process.
Against the fibre strands, also the fur layer (the coat's ``shell``, over curved skin,
the layer's hair with its multiple scattering) beside fake fur and curved skin alone:
converged floors over the object with the layer's outline, the interior and the
silhouette band (speed_vs_error.py's), and the band's mean luminance against the
strands'. Writes benchmarks/results/multibounce.md and .png (per case:
single-scattering strands, fibre strands, fake fur, fake fur with the layer,
Mitsuba-hair strands).

    .venv/bin/python benchmarks/multibounce.py [--quick] [--rounds 3]
"""

import argparse
import json
import os
import sys

import numpy as np

from common import (HERE, RESULTS, fresh_process_times, machine, render_times, save_report,
                    set_up)
from cases import (curved_scene, dachshund_case, errors, layer_scene, object_mask,
                            shape_mask, silhouette_band, sphere_case, time_to_reach,
                            timed_render)

BLONDE = (0.77, 0.62, 0.36)       # linear RGB of sRGB (228, 206, 161): a light coat
DEPTH, RR_DEPTH = 32, 16
LEGEND = ('columns: strands, single scattering | strands, fibre hair, multi-bounce | '
          'fake fur (multiple scattering) | curved + layer | strands, Mitsuba hair, '
          'multi-bounce; rows: sphere tan, sphere blonde, Dachshund')
FIBRE = 'multi-bounce, fibre strands'
FAKE_SPP = (1, 2, 4, 8, 16, 32, 64, 128)
SMOOTH = ('curved', 'layer')  # fake fur over curved skin, and with the fur layer
# equal quality that a smooth model can reach (the strands' own texture is a floor of
# 0.8-1: speed_vs_error.md): mean CIEDE2000 in the interior, and over the object with
# the layer's outline
LEVEL_INTERIOR, LEVEL_OBJECT = 1.2, 1.5
STRAND_SPP = (1, 2, 4, 8, 16, 32, 64)
ROUNDS = 3


def cases(mi, quick):
    sphere = sphere_case(mi, 41700.0, res=(128, 128) if not quick else (64, 64))
    blonde = sphere_case(mi, 41700.0, res=(128, 128) if not quick else (64, 64))
    blonde['name'] = 'sphere, blonde coat'
    blonde['scene']['ball']['bsdf']['hair_color'] = {'type': 'rgb', 'value': list(BLONDE)}
    dog = dachshund_case(mi, res=(320, 160) if not quick else (160, 80))
    sphere['name'] = 'sphere, tan coat'
    dog['name'] = 'Dachshund, tan coat'
    return [sphere, blonde, dog]


def grow_once(mi, case, workdir):
    from fakefur_mi import strands as S
    shape = dict(case['scene'][case['key']])
    shape.pop('bsdf')
    c = case['coat']
    kw = {} if case['tangent'] is None else {'tangent': case['tangent']}
    st = S.grow(mi.load_dict(shape), case['density'], c['length'], c['rb'], c['rt'], **kw)
    stem = os.path.join(workdir, case['key'])
    S.write(st, stem + '_c.txt', stem + '_t.npy')
    return st, stem + '_c.txt', stem + '_t.npy'


def with_depth(scene, depth):
    d = dict(scene)
    d['integrator'] = {'type': 'path', 'max_depth': depth, 'rr_depth': RR_DEPTH}
    return d


def configs(case, curve, tangents):
    from fakefur_mi import strands as S
    fake_ss = dict(case['scene'])
    fake_ss[case['key']] = dict(fake_ss[case['key']])
    fake_ss[case['key']]['bsdf'] = dict(fake_ss[case['key']]['bsdf'], multiple_scattering=False)
    fake_ms = with_depth(case['scene'], DEPTH)
    out = [('single scattering (goldman strands, depth 2)', with_depth(fake_ss, 2),
            with_depth(S.strand_scene(case['scene'], case['key'], curve, tangents), 2))]
    out.append((FIBRE, fake_ms,
                with_depth(S.strand_scene(case['scene'], case['key'], curve, tangents,
                                          normalization='fibre'), DEPTH)))
    out.append(('multi-bounce, Mitsuba hair', fake_ms,
                with_depth(S.strand_scene(case['scene'], case['key'], curve, tangents,
                                          bsdf='hair'), DEPTH)))
    return out


def child(index, config, method, workdir, quick):
    """Time the renders of ``method`` ('fake' or 'strands') in configuration ``config``
    (an index of configs) of case ``index`` (of cases) alone in this process; print
    {spp: seconds} as JSON."""
    mi = set_up('llvm_ad_rgb')
    case = cases(mi, quick)[index]
    if method == 'strands':
        _, curve, tangents = grow_once(mi, case, workdir)
    else:  # the strands' files are not read
        curve = tangents = os.path.join(workdir, 'unused')
    _, fake, strands = configs(case, curve, tangents)[config]
    if method in SMOOTH:
        scene = smooth_scene(mi, case, method)
    else:
        scene = mi.load_dict(fake if method == 'fake' else strands)
    counts = STRAND_SPP if method == 'strands' else FAKE_SPP
    print(json.dumps({str(n): t for n, t in render_times(mi, scene, counts).items()}))


def smooth_scene(mi, case, method):
    """The case's coat over curved skin ('curved') or with the fur layer too ('layer'),
    multi-bounce (the fibre configuration's fake fur, with the coat's options)."""
    import fakefur_mi
    d = curved_scene(case) if method == 'curved' else layer_scene(case)
    return fakefur_mi.load_dict(with_depth(d, DEPTH))


def series_times(index, quick, rounds):
    """{(config, method): {spp: seconds}} for case ``index``: each scene timed in a fresh
    process (child), alternating, the median over ``rounds`` rounds. The two multi-bounce
    configurations share fake fur's scene, timed once; curved skin and the layer are
    timed in the fibre configuration only."""
    jobs = [(0, 'fake'), (0, 'strands'), (1, 'fake'), (1, 'strands'), (1, 'curved'),
            (1, 'layer'), (2, 'strands')]
    workdir = os.path.join(RESULTS, 'multibounce_child')
    os.makedirs(workdir, exist_ok=True)
    try:
        times = fresh_process_times(jobs, lambda job: [
            sys.executable, os.path.join(HERE, 'multibounce.py'), '--child', str(index),
            str(job[0]), job[1], workdir] + (['--quick'] if quick else []), rounds)
    finally:
        for f in os.listdir(workdir):
            os.remove(os.path.join(workdir, f))
        os.rmdir(workdir)
    times[(2, 'fake')] = times[(1, 'fake')]
    return times


def run(mi, case, index, quick, rounds, ref_spp, workdir):
    st, curve, tangents = grow_once(mi, case, workdir)
    mask = object_mask(mi, case['scene'], case['key'])
    inner = object_mask(mi, case['scene'], case['key'], dilate=-3)
    strand_bytes = len(st) * (2 * 4 * 4 + 3 * 4)  # two control points (x, y, z, r), T
    times = series_times(index, quick, rounds)
    rows = []
    for config, (label, fake_dict, strand_dict) in enumerate(configs(case, curve, tangents)):
        fake, real = mi.load_dict(fake_dict), mi.load_dict(strand_dict)
        for s in (fake, real):
            timed_render(mi, s, 1, 0)  # compile
        ref, ref_s = timed_render(mi, real, ref_spp, 10 ** 6)
        conv, _ = timed_render(mi, fake, 256, 7)
        floor, floor_in = errors(conv, ref, mask), errors(conv, ref, inner)
        # error against time, both sides: the times from fresh processes (series_times)
        series, images = {}, {}
        for method, scene, spps in (('fake', fake, FAKE_SPP), ('strands', real, STRAND_SPP)):
            series[method] = []
            for spp in spps:
                img, _ = timed_render(mi, scene, spp, 100 * spp)
                images[(method, spp)] = img
                t = times[(config, method)][spp]
                series[method].append((spp, t, errors(img, ref, mask)['ciede2000'],
                                       errors(img, ref, inner)['ciede2000']))
        t64, e64, e64_in = series['strands'][-1][1:]
        reach, at_floor = {}, {}
        for where, col, f in (('all', 2, floor['ciede2000']),
                              ('interior', 3, floor_in['ciede2000'])):
            # equal quality: the first fake-fur spp at the strands' 64-spp error
            hit = next((x for x in series['fake'] if x[col] <= (e64, e64_in)[col - 2]), None)
            if hit is not None:
                reach[where] = (hit[0], hit[1])
            # equal error at fake fur's floor: fake fur within 10 % of it, strands to it
            near = next((x for x in series['fake'] if x[col] <= 1.1 * f), None)
            t_real, extrapolated = time_to_reach([x[1] for x in series['strands']],
                                                 [x[col] for x in series['strands']], f)
            if near is not None:
                at_floor[where] = (near[0], near[1], t_real, extrapolated)
        rows.append(dict(config=label, floor=floor, floor_inner=floor_in, e64=e64,
                         e64_in=e64_in, t64=t64, reach=reach, at_floor=at_floor,
                         ref_s=ref_s, ref_img=ref, fake_img=conv, images=images,
                         times={m: times[(config, m)] for m in ('fake', 'strands')}))
        print(f'{case["name"]}: {label}: floor {floor["ciede2000"]:.2f} '
              f'(inner {floor_in["ciede2000"]:.2f}), strands@64 {e64:.2f}', file=sys.stderr)
    fibre = next(r for r in rows if r['config'] == FIBRE)
    fibre['times'].update({m: times[(1, m)] for m in SMOOTH})
    return dict(name=case['name'], strands=len(st), bytes=strand_bytes,
                mask_px=int(mask.sum()), inner_px=int(inner.sum()), rows=rows, rounds=rounds,
                layer=layer_floors(mi, case, fibre))


def layer_floors(mi, case, fibre):
    """Fake fur, curved skin and curved skin with the layer (multiple scattering, depth
    32, 256 spp) against the fibre strands' reference: CIEDE2000 over the object with
    the layer's outline, its interior and the silhouette band, and the band's mean
    luminance over the strands'."""
    ref = fibre['ref_img']
    layer = smooth_scene(mi, case, 'layer')
    shell = next(s for s in layer.shapes() if s.id().endswith('_shell'))
    mask = object_mask(mi, case['scene'], case['key']) | shape_mask(
        mi, case['scene']['sensor'], shell)
    inner = object_mask(mi, case['scene'], case['key'], dilate=-3)
    band, _ = silhouette_band(mi, case, layer)
    lum = np.array([0.2126, 0.7152, 0.0722])
    out = {}
    for name, scene in (('fake fur', None),
                        ('curved skin', smooth_scene(mi, case, 'curved')),
                        ('curved + layer', layer)):
        img = fibre['fake_img'] if scene is None else timed_render(mi, scene, 256, 7)[0]
        out[name] = dict(all=errors(img, ref, mask)['ciede2000'],
                         inner=errors(img, ref, inner)['ciede2000'],
                         band=errors(img, ref, band)['ciede2000'],
                         band_lum=float((img[band] @ lum).mean() / (ref[band] @ lum).mean()),
                         img=img)
    out['px'] = (int(mask.sum()), int(inner.sum()), int(band.sum()))
    out['levels'] = level_times(mi, case, fibre, layer, mask, inner)
    return out


def level_times(mi, case, fibre, layer, mask, inner):
    """The time each method needs to come within LEVEL_INTERIOR of the fibre strands'
    reference in the interior, and within LEVEL_OBJECT over the object with the layer's
    outline: {(method, where): (seconds or None, floor)}, log-log interpolated between
    the sample counts that bracket the level (time_to_reach), None where the method's
    converged floor stays above it (fake fur does not converge to the reference) and
    extrapolated for the strands past 64 spp."""
    ref = fibre['ref_img']
    scenes = {'curved': smooth_scene(mi, case, 'curved'), 'layer': layer}
    out = {}
    for method in ('fake', 'curved', 'layer', 'strands'):
        spps = STRAND_SPP if method == 'strands' else FAKE_SPP
        imgs = [fibre['images'][(method, n)] if method in ('fake', 'strands') else
                timed_render(mi, scenes[method], n, 100 * n)[0] for n in spps]
        t = [fibre['times'][method][n] for n in spps]
        for where, m, level in (('interior', inner, LEVEL_INTERIOR),
                                ('object', mask, LEVEL_OBJECT)):
            e = [errors(img, ref, m)['ciede2000'] for img in imgs]
            if method != 'strands' and min(e) > level:
                out[(method, where)] = (None, min(e))
                continue
            sec, extrapolated = time_to_reach(t, e, level)
            out[(method, where)] = (sec, min(e), extrapolated)
    return out


def report(results, ref_spp, path):
    lines = ['# Fake fur against multi-bounce strands', '',
             f'{machine()}. Generated by `benchmarks/multibounce.py`. References: strands at '
             f'{ref_spp} spp; fake fur converged at 256 spp. Multi-bounce: `path` to depth '
             f'{DEPTH}, Russian roulette from {RR_DEPTH}. Equal quality: the strands\' mean '
             'CIEDE2000 at 64 spp (against their reference), and the time fake fur needs to '
             'reach it (the first spp of 1, 2, 4, ... 128 that does). Render times: each scene '
             'in a fresh process (the median of 3 renders after a warm-up), alternating, '
             f'medians of {results[0]["rounds"]} rounds.',
             '',
             '| case | reference | floor CIEDE2000 (interior) | floor rel. MSE | '
             'strands @64 spp, time | CIEDE2000 @64 spp (interior) | fake fur reaches it '
             '| fake fur reaches it, interior |',
             '|---|---|---:|---:|---:|---:|---:|---:|']

    def reached(row, where, floor):
        if where not in row['reach']:
            return f'no (floor {floor:.2f})'
        spp, t = row['reach'][where]
        return f'{spp} spp, {t:.3f} s: **{row["t64"] / t:.0f}x**'

    for r in results:
        for row in r['rows']:
            f, fi = row['floor'], row['floor_inner']
            lines.append(f'| {r["name"]} | {row["config"]} | {f["ciede2000"]:.2f} '
                         f'({fi["ciede2000"]:.2f}) | {f["rel_mse"]:.4f} | {row["t64"]:.2f} s | '
                         f'{row["e64"]:.2f} ({row["e64_in"]:.2f}) | '
                         f'{reached(row, "all", f["ciede2000"])} | '
                         f'{reached(row, "interior", fi["ciede2000"])} |')
    lines += ['', 'Equal error at fake fur\'s floor: the time fake fur needs to come within 10 % '
              'of its floor, and the time the strands need to reach that floor (log-log '
              'interpolated over 1-64 spp, or extrapolated), as in speed_vs_error.py.', '',
              '| case | reference | fake fur within 10 % of its floor | strands reach it | '
              'speed-up | interior: fake fur | strands | speed-up |',
              '|---|---|---:|---:|---:|---:|---:|---:|']

    def floor_cells(row, where):
        if where not in row['at_floor']:
            return ['-', '-', '-']
        spp, t, t_real, extra = row['at_floor'][where]
        return [f'{spp} spp, {t:.3f} s', f'{t_real:.3f} s' + (' (extrap.)' if extra else ''),
                f'**{t_real / t:.1f}x**']

    for r in results:
        for row in r['rows']:
            lines.append(f'| {r["name"]} | {row["config"]} | ' +
                         ' | '.join(floor_cells(row, 'all') + floor_cells(row, 'interior'))
                         + ' |')
    lines += ['', 'The fur layer against the fibre strands (multi-bounce, depth 32; the layer\'s '
              'hair with the light its single scattering loses back): converged (256 spp) mean '
              'CIEDE2000 over the object with the layer\'s outline, its interior (eroded by 3) '
              'and the silhouette band (a layer height either side of the skin\'s outline, as '
              'in speed_vs_error.py), and the band\'s mean luminance over the strands\'.', '',
              '| case | method | object | interior | silhouette band | band luminance / strands | pixels (object, interior, band) |',
              '|---|---|---:|---:|---:|---:|---|']
    for r in results:
        px = r['layer']['px']
        for name in ('fake fur', 'curved skin', 'curved + layer'):
            e = r['layer'][name]
            lines.append(f'| {r["name"]} | {name} | {e["all"]:.2f} | {e["inner"]:.2f} | '
                         f'{e["band"]:.2f} | {e["band_lum"]:.3f} | '
                         f'{px[0]:,}, {px[1]:,}, {px[2]:,} |')
    names = {'fake': 'fake fur', 'curved': 'curved skin', 'layer': 'curved + layer'}
    lines += ['', f'Equal quality that a smooth model can reach: the time to come within '
              f'{LEVEL_INTERIOR} mean CIEDE2000 of the fibre strands\' reference in the '
              f'interior, and within {LEVEL_OBJECT} over the object with the layer\'s '
              'outline (log-log interpolated between the sample counts that bracket it; '
              '"no" where the converged floor, given, stays above it; the strands '
              'extrapolated past 64 spp where marked); the speed-up is the strands\' time '
              'over the method\'s. Times as above (fresh processes).', '',
              '| case | method | interior: time | speed-up | object: time | speed-up |',
              '|---|---|---:|---:|---:|---:|']
    for r in results:
        lv = r['layer']['levels']
        for method in ('fake', 'curved', 'layer', 'strands'):
            cells = []
            for where in ('interior', 'object'):
                got = lv[(method, where)]
                if got[0] is None:
                    cells += [f'no (floor {got[1]:.2f})', '-']
                    continue
                real = lv[('strands', where)][0]
                mark = ' (extrap.)' if len(got) > 2 and got[2] else ''
                cells += [f'{got[0]:.3f} s{mark}', '1x' if method == 'strands' else
                          f'**{real / got[0]:.1f}x**']
            lines.append(f'| {r["name"]} | {names.get(method, method)} | ' +
                         ' | '.join(cells) + ' |')
    lines += ['', '| case | strands | strand geometry | fake fur | pixels (interior) |',
              '|---|---:|---:|---:|---:|']
    for r in results:
        lines.append(f'| {r["name"]} | {r["strands"]:,} | {r["bytes"] / 2 ** 20:.1f} MiB | '
                     f'0 | {r["mask_px"]:,} ({r["inner_px"]:,}) |')
    save_report(path, lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='smaller, for a smoke run')
    ap.add_argument('--rounds', type=int, default=ROUNDS,
                    help=f'rounds of fresh processes for the render times (default {ROUNDS})')
    ap.add_argument('--child', nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f'--rounds must be at least 1, got {args.rounds}')
    if args.child:
        index, config, method, workdir = args.child
        child(int(index), int(config), method, workdir, args.quick)
        return
    mi = set_up('llvm_ad_rgb')
    from fakefur_mi.images import hstack, label_image, tonemap, write_png
    ref_spp = 128 if args.quick else 512
    workdir = os.path.join(RESULTS, 'multibounce_strands')
    os.makedirs(workdir, exist_ok=True)
    results = []
    try:
        for index, case in enumerate(cases(mi, args.quick)):
            results.append(run(mi, case, index, args.quick, args.rounds, ref_spp, workdir))
    finally:
        for f in os.listdir(workdir):
            os.remove(os.path.join(workdir, f))
        os.rmdir(workdir)
    out = os.path.join(RESULTS, 'multibounce' + ('_quick' if args.quick else ''))
    report(results, ref_spp, out + '.md')
    # per case: the fibre reference, fake fur, the single-scattering reference
    panels = []
    for r in results:
        ms = r['rows'][1]
        panels.append(hstack([tonemap(r['rows'][0]['ref_img']), tonemap(ms['ref_img']),
                              tonemap(ms['fake_img']),
                              tonemap(r['layer']['curved + layer']['img']),
                              tonemap(r['rows'][2]['ref_img'])]))
    widest = max(p.shape[1] for p in panels)
    sheet = np.concatenate([np.pad(p, ((0, 6), (0, widest - p.shape[1]), (0, 0)))
                            for p in panels])
    write_png(out + '.png', label_image(sheet, [LEGEND]))
    print(open(out + '.md').read())


if __name__ == '__main__':
    main()
