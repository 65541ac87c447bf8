"""Fake fur against real fur: error against render time, and where fake fur breaks down.

For a furred sphere and the Dachshund, explicit strands are grown from the same
parameters as the fakefur coat (fakefur_mi.strands) and shaded with fakefur's
reference hair (``fakefur_strand``, fibre-normalised: it conserves energy). All bounces
(``path`` to depth 32, Russian roulette from 16; fake fur with its multiple-scattering
term). A converged strand render is the reference.
Fake fur and strands are rendered at increasing spp; for each the script records
wall time, relative MSE, mean CIEDE2000 and mean FLIP over the furred object's
pixels. Fake fur converges to its own image, so its error stops at a floor; the
script reports the time fake fur needs to come within 10 % of that floor and the
time the strands need to reach the floor, by log-log interpolation; and, at a level a
smooth model can reach, the time each method needs to come within 1.2 mean CIEDE2000 of
the reference away from the silhouette and 1.5 over the object.

Fake fur over curved skin (the coat's ``curved`` option, fakefur_mi.curvature), with
the fur layer past the skin (the coat's ``shell`` option, fakefur_mi.shells) and the
hybrid (fakefur_mi.hybrid: strands where hairs are resolved or in
silhouette, fake fur for the rest of the density), both also over curved skin, are
measured the same way:
converged error over the object, away from the silhouette and in the silhouette
band (the pixels from a layer height outside the skin's outline to a layer height
inside it), render time, and strand memory.

Render times come from fresh processes, one a method (``--child``): Dr.Jit traces
every plugin alive in a process into each render's call on BSDFs, and how it runs
that call depends on how many BSDFs exist, so a process that holds all five scenes
renders each of them at a cost that is not its own (it pulls the ratios towards 1).
In each child, at each sample count, a warm-up render and the median of 3 timed
ones (between ``dr.sync_thread()`` calls: the LLVM backend runs kernels
asynchronously); the methods alternate, ROUNDS rounds, and each time is the median
over them. The images whose errors are measured come from the main process.

Two sweeps on the sphere (converged images both sides) show where fake fur stops
being a stand-in: the coat's density (D A_h) and the camera distance (hairs per
pixel), with curved skin, the layer and the hybrid beside fake fur; the distance sweep also
gives the hybrid's seam, the error in its transition band (0.05 < w < 0.95)
against the error on either side of it.

Writes benchmarks/results/speed_vs_error.md and .png, sweeps.md and .png, and
outline.png (strands, fake fur, curved skin, with the layer, hybrid).

    .venv/bin/python benchmarks/speed_vs_error.py [--quick] [--sweeps-only | --cases-only]
        [--variant llvm_ad_rgb]
        [--rounds 3]
"""

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from cases import (STRAND_BYTES, curved_scene, dachshund_case, errors, grow, hairs_per_pixel,
                   hybrid, layer_scene, multi_bounce, object_mask, primary_hits, shape_mask,
                   silhouette_band, sphere_case, time_to_reach, timed_render)
from common import RESULTS as OUT, fresh_process_times, render_times, save_report, scratch

HERE = os.path.dirname(os.path.abspath(__file__))

METHODS = ('fake fur', 'curved skin', 'curved + layer', 'hybrid')
TIMED = METHODS + ('strands',)
EQUAL_SPP = 64  # the sample count of the equal-spp time column
ROUNDS = 3
# equal quality that a smooth model can reach (strands grown with another seed sit at
# 0.8-1 against the reference): mean CIEDE2000 in the interior, and over the object with
# the layer's outline
LEVEL_INTERIOR, LEVEL_OBJECT = 1.2, 1.5


def make_case(mi, name):
    """The case ``name`` ('sphere' or 'dachshund') of the main run, all bounces
    (cases.multi_bounce: fake fur's multiple scattering against fibre strands)."""
    return multi_bounce(sphere_case(mi, 41700.0) if name == 'sphere' else dachshund_case(mi))


def method_scene(mi, case, method, workdir):
    """The loaded scene of ``method`` (one of TIMED) for ``case``."""
    import fakefur_mi
    if method == 'fake fur':
        return mi.load_dict(case['scene'])
    if method == 'curved skin':
        return fakefur_mi.load_dict(curved_scene(case))
    if method == 'curved + layer':
        return fakefur_mi.load_dict(layer_scene(case))
    if method == 'hybrid':
        return hybrid(mi, case, workdir)[0]
    return mi.load_dict(grow(mi, case, workdir)[1])


def child(name, method, workdir, spps, variant):
    """Time ``method``'s renders of case ``name`` alone in this process: at each of
    ``spps``, a warm-up render, then the median of 3; print {spp: seconds} as JSON."""
    from fakefur_mi.scene import set_variant
    set_variant(variant)
    import mitsuba as mi
    scene = method_scene(mi, make_case(mi, name), method, workdir)
    print(json.dumps({str(n): t for n, t in render_times(mi, scene, spps).items()}))


def method_times(name, spps, workdir, variant, rounds):
    """{method: {spp: seconds}} for case ``name``: each method timed in a fresh process
    (child), the methods alternating, the median over ``rounds`` rounds. The hybrid only
    at EQUAL_SPP (it has no error curve)."""
    sub = os.path.join(workdir, 'child')
    os.makedirs(sub, exist_ok=True)

    def command(method):
        counts = [EQUAL_SPP] if method == 'hybrid' else spps
        return ([sys.executable, os.path.abspath(__file__), '--child', name, method, sub,
                 '--spps', *map(str, counts)] + (['--variant', variant] if variant else []))

    return fresh_process_times(TIMED, command, rounds)


def run_case(mi, case, spps, ref_spp, workdir, variant, rounds):
    # the scenes as the timing children load them (method_scene); the hybrid's and the
    # strands' with what the report needs of them
    scene_fake, scene_curved, scene_layer = (method_scene(mi, case, m, workdir)
                                             for m in METHODS[:3])
    st, strand_dict, write_s = grow(mi, case, workdir)
    scene_hybrid, kept = hybrid(mi, case, workdir)
    t0 = time.perf_counter()
    scene_real = mi.load_dict(strand_dict)
    load_s = time.perf_counter() - t0
    mask = object_mask(mi, case['scene'], case['key']) | shape_mask(
        mi, case['scene']['sensor'],
        next(s for s in scene_layer.shapes() if s.id().endswith('_shell')))
    band, band_px = silhouette_band(mi, case, scene_layer)
    hpp = hairs_per_pixel(mi, case, scene_fake)
    for s in (scene_fake, scene_curved, scene_layer, scene_real, scene_hybrid):  # compile
        timed_render(mi, s, 1, 0)
    ref, ref_s = timed_render(mi, scene_real, ref_spp, 10 ** 6)
    times = method_times(case['name'], spps, workdir, variant, rounds)
    inner = object_mask(mi, case['scene'], case['key'], dilate=-3)
    rows = []
    for method, scene in (('fake fur', scene_fake), ('curved skin', scene_curved),
                          ('curved + layer', scene_layer), ('strands', scene_real)):
        for spp in spps:
            img, _ = timed_render(mi, scene, spp, 1000 * spp)
            rows.append(dict(method=method, spp=spp, time=times[method][spp],
                             inner_ciede2000=errors(img, ref, inner)['ciede2000'],
                             **errors(img, ref, mask)))
    conv_spp = max(spps) * 4
    floors, images = {}, {'reference': ref}
    for method, scene, seed in (('fake fur', scene_fake, 7), ('curved skin', scene_curved, 10),
                                ('curved + layer', scene_layer, 8),
                                ('hybrid', scene_hybrid, 9)):
        img, _ = timed_render(mi, scene, conv_spp, seed)
        images[method] = img
        floors[method] = dict(all=errors(img, ref, mask), inner=errors(img, ref, inner),
                              band=errors(img, ref, band))
    # the floor that no smooth model can pass: a coat of strands grown with another seed
    # against the reference, its geometry's own per-pixel texture
    _, other_dict, _ = grow(mi, case, workdir, seed=1)
    other, _ = timed_render(mi, mi.load_dict(other_dict), conv_spp, 11)
    floors['strands, another seed'] = dict(all=errors(other, ref, mask),
                                           inner=errors(other, ref, inner),
                                           band=errors(other, ref, band))
    shell = next(s for s in scene_layer.shapes() if s.id().endswith('_shell'))
    shell_bytes = (shell.vertex_count() * 4 * (3 + 3 + 2 + 1) + shell.face_count() * 12
                   if shell.is_mesh() else 0)
    info = dict(strands=len(st), grow_s=st.seconds, write_s=write_s, load_s=load_s,
                ref_spp=ref_spp, ref_s=ref_s, hairs_per_pixel=hpp,
                d_ah=case['density'] * st.hair_area, fake_conv_spp=conv_spp,
                floor=floors['fake fur']['all'], floor_inner=floors['fake fur']['inner'],
                floors=floors, mask_px=int(mask.sum()), inner_px=int(inner.sum()),
                band_px=int(band.sum()), band_k=band_px, kept=len(kept),
                strand_bytes=len(st) * STRAND_BYTES, hybrid_bytes=len(kept) * STRAND_BYTES,
                shell_bytes=shell_bytes, rounds=rounds,
                times={m: times[m][EQUAL_SPP] for m in TIMED})
    fake = [r for r in rows if r['method'] == 'fake fur']
    real = [r for r in rows if r['method'] == 'strands']
    summary = {}
    for metric in ('ciede2000', 'rel_mse'):
        f = info['floor'][metric]
        fe = [r[metric] for r in fake]
        i = next((k for k, v in enumerate(fe) if v <= 1.1 * f), None)
        t_fake = fake[i]['time'] if i is not None else float('nan')
        t_real, extrapolated = time_to_reach([r['time'] for r in real],
                                             [r[metric] for r in real], f)
        summary[metric] = dict(floor=f, t_fake=t_fake, t_real=t_real,
                               extrapolated=extrapolated, ratio=t_real / t_fake)
    info['levels'] = level_times(rows)
    return rows, info, summary, images


def level_times(rows):
    """{(method, where): (seconds or None, least error, extrapolated)}: the time each
    method of ``rows`` needs to come within LEVEL_INTERIOR of the reference in the
    interior and LEVEL_OBJECT over the object (log-log interpolated, time_to_reach);
    None where a fake-fur method's error stays above the level at every spp (it
    converges to its own image, not the reference's)."""
    out = {}
    for method in ('fake fur', 'curved skin', 'curved + layer', 'strands'):
        r = [x for x in rows if x['method'] == method]
        for where, col, level in (('interior', 'inner_ciede2000', LEVEL_INTERIOR),
                                  ('object', 'ciede2000', LEVEL_OBJECT)):
            e = [x[col] for x in r]
            if method != 'strands' and min(e) > level:
                out[(method, where)] = (None, min(e), False)
                continue
            sec, extrapolated = time_to_reach([x['time'] for x in r], e, level)
            out[(method, where)] = (sec, min(e), extrapolated)
    return out


def sweep(mi, spp_fake, spp_real, workdir, quick):
    """Converged fake fur against converged strands on the sphere."""
    out = []
    base = 41700.0
    densities = (0.25, 1.0, 4.0) if quick else (0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
    for k in densities:
        case = multi_bounce(sphere_case(mi, base * k, res=(128, 128)))
        out.append(('density', k, sweep_point(mi, case, spp_fake, spp_real, workdir)))
    distances = (4.5, 1.6, 1.12) if quick else (4.5, 2.5, 1.6, 1.25, 1.12)
    for dist in distances:
        case = multi_bounce(sphere_case(mi, base, distance=dist, res=(128, 128)))
        out.append(('distance', dist, sweep_point(mi, case, spp_fake, spp_real, workdir)))
    return out


def sweep_point(mi, case, spp_fake, spp_real, workdir):
    import fakefur_mi
    scene_fake = mi.load_dict(case['scene'])
    scene_curved = fakefur_mi.load_dict(curved_scene(case))
    scene_layer = fakefur_mi.load_dict(layer_scene(case))
    st, strand_dict, _ = grow(mi, case, workdir)
    scene_real = mi.load_dict(strand_dict)
    scene_hybrid, kept = hybrid(mi, case, workdir)
    mask = object_mask(mi, case['scene'], case['key'])
    inner_m = object_mask(mi, case['scene'], case['key'], dilate=-3)
    ref, _ = timed_render(mi, scene_real, spp_real, 3)
    e = {}
    for name, scene, seed in (('', scene_fake, 4), ('curved_', scene_curved, 7),
                              ('layer_', scene_layer, 5), ('hybrid_', scene_hybrid, 6)):
        img, _ = timed_render(mi, scene, spp_fake, seed)
        for k, v in errors(img, ref, mask).items():
            e[name + k] = v
        for k, v in errors(img, ref, inner_m).items():
            e[name + 'inner_' + k] = v
        if name == 'hybrid_':
            e.update(seam(mi, case, img, ref, mask))
    e.update(hairs_per_pixel=hairs_per_pixel(mi, case, scene_fake),
             d_ah=case['density'] * st.hair_area, strands=len(st), kept=len(kept))
    return e


def seam(mi, case, img, ref, mask):
    """The hybrid's transition band (pixels whose first hit on the skin has
    0.05 < w < 0.95) and its two sides: mean CIEDE2000 against the strands in each."""
    from fakefur_mi import hybrid as H, metrics
    si, h_, w_ = primary_hits(mi, case['scene']['sensor'],
                              dict(case['scene'][case['key']], bsdf={'type': 'diffuse'}))
    c = case['coat']
    cam = H.Camera.from_dict(case['scene']['sensor'])
    w = np.array(H.strand_weight(cam, si.p, si.sh_frame.n, case['density'],
                                   0.5 * (c['rb'] + c['rt']),
                                   margin=H.MARGIN_LENGTHS * c['length']))
    w = np.broadcast_to(w, (h_ * w_,)).reshape(h_, w_)
    valid = np.array(si.is_valid()).reshape(h_, w_) & mask
    out = {}
    for name, m in (('seam_band', valid & (w > 0.05) & (w < 0.95)),
                    ('seam_strands', valid & (w >= 0.95)), ('seam_fake', valid & (w <= 0.05))):
        out[name + '_px'] = int(m.sum())
        out[name] = metrics.ciede2000(img, ref, m) if m.sum() >= 20 else None
    return out


def plot(results, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(results), figsize=(6 * len(results), 4.2))
    axes = np.atleast_1d(axes)
    for ax, (name, (rows, info, summary, _)) in zip(axes, results.items()):
        for method, style in (('fake fur', 'o-'), ('curved skin', 'v-'),
                              ('curved + layer', '^-'), ('strands', 's-')):
            r = [x for x in rows if x['method'] == method]
            ax.loglog([x['time'] for x in r], [x['ciede2000'] for x in r], style, label=method)
            for x in r:
                ax.annotate(str(x['spp']), (x['time'], x['ciede2000']), fontsize=7,
                            xytext=(3, 3), textcoords='offset points')
        ax.axhline(info['floor']['ciede2000'], color='C0', ls='--', lw=1,
                   label=f'fake fur floor ({info["fake_conv_spp"]} spp)')
        ax.set_xlabel('render time [s]')
        ax.set_ylabel('mean CIEDE2000 vs converged strands')
        ax.set_title(f'{name}: {info["strands"]:,} strands, '
                     f'{info["hairs_per_pixel"]:.1f} hairs/pixel')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_sweeps(points, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, kind, xlabel in ((axes[0], 'density', 'coat density D A_h'),
                             (axes[1], 'distance', 'hairs per pixel')):
        pts = [p for p in points if p[0] == kind]
        x = [p[2]['d_ah'] if kind == 'density' else p[2]['hairs_per_pixel'] for p in pts]
        ax.semilogx(x, [p[2]['ciede2000'] for p in pts], 'o-', label='fake fur, whole sphere')
        ax.semilogx(x, [p[2]['inner_ciede2000'] for p in pts], 's--',
                    label='fake fur, away from the silhouette')
        ax.semilogx(x, [p[2]['curved_ciede2000'] for p in pts], 'v-',
                    label='curved skin, whole sphere')
        ax.semilogx(x, [p[2]['curved_inner_ciede2000'] for p in pts], 'v--',
                    label='curved skin, away from the silhouette')
        ax.semilogx(x, [p[2]['layer_ciede2000'] for p in pts], '^-',
                    label='curved + layer, whole sphere')
        ax.semilogx(x, [p[2]['hybrid_ciede2000'] for p in pts], 'D-',
                    label='hybrid, whole sphere')
        ax.axhline(1.0, color='gray', ls='--', lw=1, label='1 CIEDE2000')
        ax.set_xlabel(xlabel)
        ax.set_ylabel('mean CIEDE2000, converged, vs strands')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title('sphere: coat density')
    axes[1].set_title('sphere: camera distance')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


OUTLINE_LEGEND = ('columns: strands (reference) | fake fur | curved skin | curved + layer | '
                  'hybrid; rows: sphere, Dachshund')


def outline_sheet(results, path):
    """Per case: strands, fake fur, over curved skin, with the layer, the hybrid."""
    from fakefur_mi.images import hstack, label_image, tonemap, write_png
    panels = []
    for name, (_, _, _, imgs) in results.items():
        panels.append(hstack([tonemap(imgs[k]) for k in ('reference',) + METHODS]))
    widest = max(p.shape[1] for p in panels)
    sheet = np.concatenate([np.pad(p, ((0, 6), (0, widest - p.shape[1]), (0, 0)))
                            for p in panels])
    write_png(path, label_image(sheet, [OUTLINE_LEGEND]))


def fmt(x, digits=4):
    return '-' if x is None else f'{x:.{digits}g}'


def report_sweeps(sweeps, machine, path):
    lines = ['# Where fake fur stops being a stand-in (sphere, converged images)', '',
             f'Machine: {machine}. Generated by `benchmarks/speed_vs_error.py`. Converged '
             'fake fur (256 spp) against converged strands (512 spp), all bounces (`path` '
             'to depth 32, fake fur\'s multiple scattering against fibre strands); '
             '"interior": the sphere eroded by 3 pixels, away from the silhouette. '
             '"fake fur": Goldman\'s flat skin; "curved": over curved skin (the coat\'s '
             '`curved`); "layer": curved, with the fur layer past the skin (`shell`); '
             '"hybrid": curved, `fakefur_mi.hybrid` (strands where hairs are resolved or in '
             'silhouette, fake fur for the rest of the density); its strands as a share of '
             'the full coat\'s (strand memory is proportional).', '',
             '| sweep | value | D A_h | hairs/pixel | strands | CIEDE2000 fake fur | '
             'interior | curved | interior | curved + layer | interior | hybrid | interior | '
             'hybrid strands (memory share) |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for kind, v, e in sweeps:
        lines.append(f'| {kind} | {v:g} | {e["d_ah"]:.2f} | {e["hairs_per_pixel"]:.2f} | '
                     f'{e["strands"]:,} | {fmt(e["ciede2000"])} | {fmt(e["inner_ciede2000"])} | '
                     f'{fmt(e["curved_ciede2000"])} | {fmt(e["curved_inner_ciede2000"])} | '
                     f'{fmt(e["layer_ciede2000"])} | {fmt(e["layer_inner_ciede2000"])} | '
                     f'{fmt(e["hybrid_ciede2000"])} | {fmt(e["hybrid_inner_ciede2000"])} | '
                     f'{e["kept"]:,} ({e["kept"] / e["strands"]:.1%}) |')
    lines += ['', 'The hybrid\'s seam (distance sweep): mean CIEDE2000 against the strands in '
              'its transition band (0.05 < w < 0.95 at the pixel\'s first skin point) and on '
              'either side of it; pixels in each.', '',
              '| distance | hairs/pixel | transition band | strands side (w >= 0.95) | '
              'fake fur side (w <= 0.05) | step (band - mean of sides) |',
              '|---:|---:|---:|---:|---:|---:|']
    for kind, v, e in sweeps:
        if kind != 'distance':
            continue
        sides = [x for x in (e['seam_strands'], e['seam_fake']) if x is not None]
        step = (e['seam_band'] - sum(sides) / len(sides)) if e['seam_band'] is not None \
            and sides else None
        cell = lambda x, n: '-' if x is None else f'{x:.2f} ({n:,} px)'  # noqa: E731
        lines.append(f'| {v:g} | {e["hairs_per_pixel"]:.2f} | '
                     f'{cell(e["seam_band"], e["seam_band_px"])} | '
                     f'{cell(e["seam_strands"], e["seam_strands_px"])} | '
                     f'{cell(e["seam_fake"], e["seam_fake_px"])} | '
                     f'{"-" if step is None else f"{step:+.2f}"} |')
    save_report(path, lines)


def report(results, machine, path):
    lines = ['# Fake fur against real fur: speed and error', '',
             f'Machine: {machine}. Generated by `benchmarks/speed_vs_error.py`.', '']
    for name, (rows, info, summary, _) in results.items():
        lines += [f'## {name}', '',
                  f'{info["strands"]:,} strands (D A_h = {info["d_ah"]:.2f}, '
                  f'{info["hairs_per_pixel"]:.1f} hairs per pixel), grown in '
                  f'{info["grow_s"]:.2f} s, written in {info["write_s"]:.1f} s, loaded in '
                  f'{info["load_s"]:.1f} s. Reference: strands at {info["ref_spp"]} spp, '
                  f'{info["ref_s"]:.1f} s. All bounces: `path` to depth 32 (Russian '
                  'roulette from 16), fake fur with its multiple-scattering term, the '
                  'strands with the fibre-normalised hair. Errors over '
                  f'{info["mask_px"]:,} pixels of the object.', '',
                  f'Times: each method in a fresh process (median of 3 renders after a '
                  f'warm-up), the methods alternating, medians of {info["rounds"]} rounds.',
                  '',
                  '| method | spp | time [s] | rel. MSE | mean CIEDE2000 | mean FLIP |',
                  '|---|---:|---:|---:|---:|---:|']
        for r in rows:
            lines.append(f'| {r["method"]} | {r["spp"]} | {r["time"]:.3f} | '
                         f'{fmt(r["rel_mse"])} | {fmt(r["ciede2000"])} | {fmt(r["flip"])} |')
        f, fi = info['floor'], info['floor_inner']
        lines += ['', f'Fake fur floor ({info["fake_conv_spp"]} spp): rel. MSE '
                  f'{fmt(f["rel_mse"])}, CIEDE2000 {fmt(f["ciede2000"])}, FLIP {fmt(f["flip"])}; '
                  f'away from the silhouette ({info["inner_px"]:,} pixels, the object eroded '
                  f'by 3): rel. MSE {fmt(fi["rel_mse"])}, CIEDE2000 {fmt(fi["ciede2000"])}, '
                  f'FLIP {fmt(fi["flip"])}.', '']
        for metric, s in summary.items():
            lines.append(f'- {metric}: fake fur within 10 % of its floor in {s["t_fake"]:.3f} s; '
                         f'strands reach that floor in {s["t_real"]:.3f} s'
                         f'{" (extrapolated)" if s["extrapolated"] else ""}: '
                         f'**{s["ratio"]:.0f}x**.')
        lines += ['', f'Equal quality that a smooth model can reach: the time to come within '
                  f'{LEVEL_INTERIOR} mean CIEDE2000 of the reference away from the '
                  f'silhouette, and within {LEVEL_OBJECT} over the object (the layer\'s '
                  'outline included), log-log interpolated between the sample counts that '
                  'bracket it ("no" where the method\'s least error, given, stays above '
                  'it; "extrap." past the strands\' last sample count); the speed-up is the '
                  'strands\' time over the method\'s.', '',
                  '| method | interior: time | speed-up | object: time | speed-up |',
                  '|---|---:|---:|---:|---:|']
        lv = info['levels']
        for m in ('fake fur', 'curved skin', 'curved + layer', 'strands'):
            cells = []
            for where in ('interior', 'object'):
                sec, least, extrapolated = lv[(m, where)]
                if sec is None:
                    cells += [f'no (least {least:.2f})', '-']
                    continue
                cells += [f'{sec:.3f} s' + (' (extrap.)' if extrapolated else ''),
                          '1x' if m == 'strands' else
                          f'**{lv[("strands", where)][0] / sec:.1f}x**']
            lines.append(f'| {m} | ' + ' | '.join(cells) + ' |')
        t = info['times']
        lines += ['', f'The outline ({info["fake_conv_spp"]} spp, converged): mean CIEDE2000 '
                  f'over the object ({info["mask_px"]:,} px, the layer\'s outline included), '
                  f'away from the silhouette ({info["inner_px"]:,} px) and in the silhouette '
                  f'band ({info["band_px"]:,} px: a layer height, {info["band_k"]} px, '
                  f'either side of the skin\'s outline); render time at {EQUAL_SPP} spp (as above, '
                  'each method in a fresh process); strand geometry. The last '
                  'row is a coat of strands grown with another seed against the reference: '
                  'its geometry\'s own texture, a floor for any smooth model.', '',
                  f'| method | CIEDE2000 | interior | silhouette band | time @{EQUAL_SPP} spp | '
                  'vs fake fur | strand geometry |',
                  '|---|---:|---:|---:|---:|---:|---:|']
        mem = {'fake fur': 0, 'curved skin': 0, 'curved + layer': info['shell_bytes'],
               'hybrid': info['hybrid_bytes'], 'strands': info['strand_bytes']}
        for m in METHODS:
            fl = info['floors'][m]
            lines.append(f'| {m} | {fl["all"]["ciede2000"]:.2f} | {fl["inner"]["ciede2000"]:.2f} | '
                         f'{fl["band"]["ciede2000"]:.2f} | {t[m]:.3f} s | '
                         f'{t[m] / t["fake fur"]:.2f}x | {mem[m] / 2 ** 20:.1f} MiB'
                         + (' (shell mesh)' if m == 'curved + layer' else '') + ' |')
        lines.append(f'| strands (reference) | - | - | - | {t["strands"]:.3f} s | '
                     f'{t["strands"] / t["fake fur"]:.2f}x | '
                     f'{mem["strands"] / 2 ** 20:.1f} MiB |')
        fl = info['floors']['strands, another seed']
        lines.append(f'| strands grown with another seed | {fl["all"]["ciede2000"]:.2f} | '
                     f'{fl["inner"]["ciede2000"]:.2f} | {fl["band"]["ciede2000"]:.2f} | - | - | '
                     f'{mem["strands"] / 2 ** 20:.1f} MiB |')
        lines.append('')
    save_report(path, lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--variant', default=None)
    ap.add_argument('--quick', action='store_true', help='smaller, for a smoke run')
    only = ap.add_mutually_exclusive_group()
    only.add_argument('--sweeps-only', action='store_true', help='only the two sweeps')
    only.add_argument('--cases-only', action='store_true',
                      help='only the two timed cases, not the sweeps')
    ap.add_argument('--rounds', type=int, default=ROUNDS,
                    help=f'rounds of fresh processes for the render times (default {ROUNDS})')
    ap.add_argument('--child', nargs=3, help=argparse.SUPPRESS)
    ap.add_argument('--spps', type=int, nargs='+', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f'--rounds must be at least 1, got {args.rounds}')
    if args.child:
        child(*args.child, args.spps, args.variant)
        return
    import mitsuba as mi
    from fakefur_mi.images import tonemap, write_png
    from fakefur_mi.scene import set_variant
    variant = set_variant(args.variant)
    os.makedirs(OUT, exist_ok=True)
    spps = [1, 2, 4, 8, 16, 32, 64] if args.quick else [1, 2, 4, 8, 16, 32, 64, 128]
    ref_spp = 1024 if args.quick else 2048
    machine = (f'{platform.machine()} {os.cpu_count()} cores, {platform.system()}, '
               f'Mitsuba {mi.__version__} {variant}')
    with scratch('strands') as workdir:
        if not args.sweeps_only:
            cases = {name: make_case(mi, name) for name in ('sphere', 'dachshund')}
            results = {}
            for name, case in cases.items():
                print(f'{name}: ...', file=sys.stderr)
                results[name] = run_case(mi, case, spps, ref_spp, workdir, variant,
                                         args.rounds)
                imgs = results[name][3]
                write_png(os.path.join(OUT, f'{name}_reference.png'), tonemap(imgs['reference']))
                write_png(os.path.join(OUT, f'{name}_fake.png'), tonemap(imgs['fake fur']))
            plot(results, os.path.join(OUT, 'speed_vs_error.png'))
            outline_sheet(results, os.path.join(OUT, 'outline.png'))
            report(results, machine, os.path.join(OUT, 'speed_vs_error.md'))
            print(open(os.path.join(OUT, 'speed_vs_error.md')).read())
        if args.cases_only:
            return
        points = sweep(mi, 256, 256 if args.quick else 512, workdir, args.quick)
        plot_sweeps(points, os.path.join(OUT, 'sweeps.png'))
        report_sweeps(points, machine, os.path.join(OUT, 'sweeps.md'))
        print(open(os.path.join(OUT, 'sweeps.md')).read())


if __name__ == '__main__':
    main()
