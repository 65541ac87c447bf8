"""A hundred and one Dachshunds: what a crowd costs with fake fur and with strands.

For 1, 4, 16 and 101 dogs of scenes/crowd.py (960x540, 16 spp, path depth 4), each
configuration in a fresh process (its peak memory is its own):

- **fake fur**: the crowd as it ships, one mesh placed by instances, one coat whose
  textures give each dog its coat (fakefur_mi/plugins/fakefur_herd.py);
- **fake fur + layer**: a mesh of its own per dog, with the fur layer (`shell`, over
  curved skin);
- **the hybrid, a coat per dog**: the coat's `hybrid` (strands where a hair covers a
  pixel or at the outline, fake fur elsewhere) on meshes of their own; its strands are
  grown with one colour and one density, so each dog has a coat of its own (its
  colouring's colours, the full D without the thinning of the belly and legs), as a
  user would write it; timed, not compared (its coat is not the strands' coat), and up
  to HYBRID_MAX dogs (a coat and strands per dog compile per dog);
- **strands**: strands grown per dog at the coat's density (thinned where the coat is,
  with the dog's own hair direction), the fibre hair with the dog's colour, over the
  skin;
- **one groom, instanced**: the strands of one dog grown once and placed with its mesh
  by the same instances (what a strand user would try; its strands keep the groom's own
  hair directions, so it is timed, not compared);
- **a coat per dog** (1, 4, 16, 32 dogs): the same crowd with a fakefur BSDF per dog,
  to measure what Dr.Jit's tracing of every instance costs (compile time).

Set-up is everything before the first render (grow, write and load for strands; load,
curvature and layer for fake fur); render the median of 2 renders after a warm-up one
(which the compile time is part of; each child has a home of its own, so that Dr.Jit's
kernel cache under ~/.drjit starts empty). Strands stop before they would need more than
80 % of the memory this machine has free: the cap comes from a line through the peak
memory of the counts that ran (extrapolated, and said so). Error: mean CIEDE2000 over
the dogs (eroded by 2 pixels) of fake fur at 256 spp against the strands at 256 spp,
for the counts whose strands fit, at 480x270, multi-bounce (path depth 32, as
multibounce.py's references).

Writes benchmarks/results/crowd.md, crowd.png (cost against dogs and hairs) and
crowd_render.png (the 101 at 64 spp, the README's picture).

    .venv/bin/python benchmarks/crowd.py [--counts 1 4 16 101] [--quick] [--errors-only]
"""

import argparse
import functools
import importlib.util
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from cases import grown
from common import RESULTS, ROOT, machine, render_times, set_up, write_report

SCENE = os.path.join(ROOT, 'scenes', 'crowd.py')
STRAND_BYTES = 2 * 4 * 4 + 3 * 4   # two control points (x, y, z, r) and a tangent
MESH_BYTES = 19520 * 11 * 4 + 39036 * 3 * 4  # the Dachshund's vertices and faces
DISTINCT = (1, 4, 16, 32)
LAYER_MAX = 16    # the layer's shells are a BSDF each: its compile grows with the dogs
HYBRID_MAX = 16   # so are the hybrid's coats and strands, one per dog
MODES = ('fake fur', 'fake fur + layer', 'hybrid, a coat per dog', 'strands',
         'one groom, instanced')


def crowd_module(density=None, radii=None):
    """scenes/crowd.py as a module; ``density``: its make_scene's D (default the crowd's);
    ``radii``: the coat's (radius_base, radius_tip) (default the crowd's)."""
    spec = importlib.util.spec_from_file_location('crowd_scene', SCENE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    make = module.make_scene
    if density is not None:
        make = functools.partial(make, density=density)
    if radii is not None:
        def make(*a, _make=make, **k):
            d = _make(*a, **k)
            d['coat'] = dict(d['coat'], radius_base=float(radii[0]),
                             radius_tip=float(radii[1]))
            return d
    module.make_scene = make
    return module


def peak_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


# -- the children: one configuration each ------------------------------------------

def grown_strands(mi, scene, coat, workdir):
    """Strands for each dog's own mesh in ``scene`` (a mesh per dog): the coat's full
    density grown with its hair direction, each root kept with the coat's density there
    over the full one. Written as one curve file; (curve, tangents, count, grow s,
    write s)."""
    import drjit as dr
    from fakefur_mi import strands as S
    density = coat.texture('density')
    full = float(dr.slice(density.mean()))
    keep = []
    t0 = time.perf_counter()
    for shape in scene.shapes():
        if not shape.id().startswith('dog_'):
            continue
        g = S.grow(shape, full, coat_value(coat, 'length'), coat_value(coat, 'radius_base'),
                   coat_value(coat, 'radius_tip'), seed=int(shape.id()[4:]),
                   direction=coat.hair_direction)
        si = dr.zeros(mi.SurfaceInteraction3f, len(g))
        si.p = mi.Point3f(g.roots.T)
        d = np.array(density.eval_1(si))
        rng = np.random.default_rng(len(keep))
        k = rng.random(len(g)) < d / full
        keep.append(S.Strands(g.roots[k], g.tangents[k], g.length, g.radius_base,
                              g.radius_tip, 0.0, g.normals[k]))
    t_grow = time.perf_counter() - t0
    all_ = S.Strands(np.concatenate([k.roots for k in keep]),
                     np.concatenate([k.tangents for k in keep]), keep[0].length,
                     keep[0].radius_base, keep[0].radius_tip)
    curve, tangents = os.path.join(workdir, 'c.txt'), os.path.join(workdir, 't.npy')
    t0 = time.perf_counter()
    S.write(all_, curve, tangents)
    return curve, tangents, len(all_), t_grow, time.perf_counter() - t0


def coat_value(coat, name):
    import drjit as dr
    return float(dr.slice(coat.texture(name).mean()))


def strand_scene_dict(d, coat, curve, tangents):
    """The crowd's dict ``d`` (a mesh per dog) with the skin Lambertian (the dogs'
    skin colour) under the strands (the fibre hair, the dogs' hair colour)."""
    out = {k: v for k, v in d.items() if k != 'coat'}
    skin = {'type': 'diffuse', 'reflectance': coat.texture('skin_color')}
    for k in out:
        if k.startswith('dog_'):
            out[k] = dict(out[k], bsdf=skin)
    out['strands'] = {'type': 'linearcurve', 'filename': curve, 'bsdf': {
        'type': 'fakefur_strand', 'tangents': tangents, 'normalization': 'fibre',
        'hair_color': coat.texture('hair_color'), 'kd': 0.5, 'ks': 0.5}}
    return out


def groom_scene_dict(mi, d, coat_dict, workdir):
    """The crowd with one groom: one dog's strands (grown at the origin, its mesh's own
    hair directions, thinned as the coat) in the shapegroup with the mesh."""
    from fakefur_mi.plugins import fakefur_herd as crowd
    from fakefur_mi import strands as S
    from fakefur_mi.scenes.dachshund import HYBRID_COAT, MESH
    t0 = time.perf_counter()
    mesh = mi.load_dict({'type': 'ply', 'filename': MESH})
    g = S.grow(mesh, HYBRID_COAT['density'], HYBRID_COAT['length'],
               HYBRID_COAT['radius_base'], HYBRID_COAT['radius_tip'], seed=0)
    q = mi.Vector3f(g.roots.T)
    keep = np.random.default_rng(0).random(len(g)) < np.array(crowd.thinning(q))
    g = S.Strands(g.roots[keep], g.tangents[keep], g.length, g.radius_base, g.radius_tip)
    t_grow = time.perf_counter() - t0
    curve, tangents = os.path.join(workdir, 'g.txt'), os.path.join(workdir, 'g.npy')
    t0 = time.perf_counter()
    S.write(g, curve, tangents)
    t_write = time.perf_counter() - t0
    herd = coat_dict
    skin = {'type': 'diffuse', 'reflectance': herd['skin_color']}
    d = dict(d)
    d.pop('coat')
    d['dachshund'] = {'type': 'shapegroup',
                      'dog': {'type': 'ply', 'filename': MESH, 'bsdf': skin},
                      'groom': {'type': 'linearcurve', 'filename': curve, 'bsdf': {
                          'type': 'fakefur_strand', 'tangents': tangents,
                          'normalization': 'fibre', 'hair_color': herd['hair_color'],
                          'kd': 0.5, 'ks': 0.5}}}
    return d, len(g), t_grow, t_write


def timed(mi, scene, spp, repeats=2):
    """(first render s, kernel compile s, median render s: common.render_times after
    it)."""
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    dr.sync_thread()
    t0 = time.perf_counter()
    dr.eval(mi.render(scene, spp=spp, seed=0))
    dr.sync_thread()
    first = time.perf_counter() - t0
    compile_s = sum(k.get('codegen_time', 0) + k.get('backend_time', 0)
                    for k in dr.kernel_history()) / 1000
    return first, compile_s, render_times(mi, scene, [spp], repeats)[spp]


def child(mode, count, res, spp, density=None, radii=None):
    """One configuration's figures; ``density``: the coat's D, ``radii`` its hairs'
    (radius_base, radius_tip) (default the crowd's)."""
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi
    module = crowd_module(density, radii)
    w, h = res
    out = {'mode': mode, 'count': count}
    with tempfile.TemporaryDirectory() as workdir:
        t0 = time.perf_counter()
        if mode == 'fake fur':
            scene = fakefur_mi.load_dict(module.make_scene(count=count, width=w, height=h))
            out['geometry_mb'] = (MESH_BYTES + 64 * count) / 2 ** 20
        elif mode == 'fake fur + layer':
            scene = fakefur_mi.load_dict(module.make_scene(count=count, layer=True,
                                                           width=w, height=h))
            out['geometry_mb'] = 2 * MESH_BYTES * count / 2 ** 20
        elif mode in ('a coat per dog', 'hybrid, a coat per dog'):
            # as a scene without fakefur_herd would give each dog its coat: its own BSDF
            # with the dog's colours; the hybrid grows strands of one colour and one
            # density, so it needs that, and the full D (no thinning) on every dog
            from fakefur_mi.plugins import fakefur_herd as crowd
            d = module.make_scene(count=count, instanced=False, width=w, height=h)
            coat = d.pop('coat')
            if mode.startswith('hybrid'):
                coat = dict(coat, hybrid=True, density=coat['density']['density'])
            for i, dog in enumerate(crowd.layout(count)):
                hair, skin, _, _ = crowd.coat_colours(dog)
                d[f'dog_{i:03d}'] = dict(d[f'dog_{i:03d}'], bsdf=dict(
                    coat, hair_color={'type': 'rgb', 'value': [float(c) for c in hair]},
                    skin_color={'type': 'rgb', 'value': [float(c) for c in skin]}))
            scene = fakefur_mi.load_dict(d)
            n = sum(s.primitive_count() for s in scene.shapes()
                    if s.id().endswith('_strands'))
            out['geometry_mb'] = (MESH_BYTES * count + n * STRAND_BYTES) / 2 ** 20
            if mode.startswith('hybrid'):
                out['strands'] = n
        elif mode == 'strands':
            d = module.make_scene(count=count, instanced=False, width=w, height=h)
            fur = fakefur_mi.load_dict(d)
            coat = next(s for s in fur.shapes() if s.id() == 'dog_000').bsdf()
            curve, tangents, n, t_grow, t_write = grown_strands(mi, fur, coat, workdir)
            t1 = time.perf_counter()
            scene = mi.load_dict(strand_scene_dict(d, coat, curve, tangents))
            out.update(strands=n, grow_s=t_grow, write_s=t_write,
                       load_s=time.perf_counter() - t1,
                       geometry_mb=(n * STRAND_BYTES + MESH_BYTES * count) / 2 ** 20)
        elif mode == 'one groom, instanced':
            d = module.make_scene(count=count, width=w, height=h)
            gd, n, t_grow, t_write = groom_scene_dict(mi, d, d['coat'], workdir)
            t1 = time.perf_counter()
            scene = mi.load_dict(gd)
            out.update(strands=n, grow_s=t_grow, write_s=t_write,
                       load_s=time.perf_counter() - t1,
                       geometry_mb=(n * STRAND_BYTES + MESH_BYTES + 64 * count) / 2 ** 20)
        out['setup_s'] = time.perf_counter() - t0
        out['first_s'], out['compile_s'], out['render_s'] = timed(mi, scene, spp)
    out['peak_gb'] = peak_gb()
    return out


def error_child(count, res, spp, density=None, radii=None):
    """Fake fur against the strands of the same crowd: mean CIEDE2000 over the dogs."""
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi
    from fakefur_mi import metrics
    module = crowd_module(density, radii)
    w, h = res
    # multi-bounce as multibounce.py's references: the strands' light between hairs
    # needs more bounces than the crowd's depth 4 keeps
    deep = {'type': 'path', 'max_depth': 32, 'rr_depth': 16}
    with tempfile.TemporaryDirectory() as workdir:
        d = dict(module.make_scene(count=count, instanced=False, width=w, height=h),
                 integrator=deep)
        fur = fakefur_mi.load_dict(d)
        coat = next(s for s in fur.shapes() if s.id() == 'dog_000').bsdf()
        curve, tangents, n, _, _ = grown_strands(mi, fur, coat, workdir)
        ref = np.array(mi.render(mi.load_dict(strand_scene_dict(d, coat, curve, tangents)),
                                 spp=spp, seed=1), np.float64)[..., :3]
    fake = np.array(mi.render(fakefur_mi.load_dict(dict(module.make_scene(
        count=count, width=w, height=h), integrator=deep)), spp=spp, seed=2),
        np.float64)[..., :3]
    mask = grown(dogs_mask(mi, d), -2)
    return {'count': count, 'strands': n, 'pixels': int(mask.sum()),
            'ciede2000': float(metrics.ciede2000(fake, ref, mask)),
            'luminance_ratio': float((fake[mask] @ [0.2126, 0.7152, 0.0722]).mean() /
                                     (ref[mask] @ [0.2126, 0.7152, 0.0722]).mean())}


def dogs_mask(mi, d):
    """The pixels that see a dog of the crowd's dict ``d`` (its meshes, diffuse, under
    its sensor: a depth AOV)."""
    dogs = {k: v for k, v in d.items() if k.startswith('dog_') or k == 'sensor'}
    dogs.update(type='scene', integrator={'type': 'aov', 'aovs': 'dd:depth'})
    for k in dogs:
        if k.startswith('dog_'):
            dogs[k] = dict(dogs[k], bsdf={'type': 'diffuse'})
    return np.array(mi.render(mi.load_dict(dogs), spp=1))[..., 0] > 0


def picture(path, spp):
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi
    from fakefur_mi import images
    scene = fakefur_mi.load_dict(crowd_module().make_scene(count=101))
    img = np.array(mi.render(scene, spp=spp), np.float64)[..., :3]
    images.write_png(path, images.tonemap(img))


# -- the parent ---------------------------------------------------------------------

def run_child(*args, script=__file__):
    """One configuration of ``script`` (this one by default) in a fresh process
    (``--child`` with ``args`` as JSON), with a home of its own: Dr.Jit keeps the
    kernels it compiled under ~/.drjit, and a later process would find them there, so
    every child compiles as a first render on a new machine does. Returns the JSON of
    its last line of output."""
    with tempfile.TemporaryDirectory() as home:
        r = subprocess.run([sys.executable, script, '--child', json.dumps(args)],
                           capture_output=True, text=True, env=dict(os.environ, HOME=home))
    if r.returncode != 0:
        raise RuntimeError(f'child {args} failed: {r.stderr[-2000:]}')
    return json.loads(r.stdout.strip().splitlines()[-1])


def available_gb():
    from fakefur_mi.scene import available_memory
    return (available_memory() or 0) / 2 ** 30


def hairs_per_dog():
    """The coat's hairs on one dog: D times the skin's area times the mean thinning."""
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import drjit as dr
    from fakefur_mi.plugins import fakefur_herd as crowd
    from fakefur_mi.scenes.dachshund import HYBRID_COAT, MESH
    mesh = mi.load_dict({'type': 'ply', 'filename': MESH})
    rng = np.random.default_rng(0)
    ps = mesh.sample_position(0.0, mi.Point2f(rng.random((2, 200000)).astype(np.float32)))
    thin = float(np.mean(np.array(crowd.thinning(ps.p))))
    return HYBRID_COAT['density'] * float(dr.slice(mesh.surface_area())) * thin


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--counts', type=int, nargs='+', default=[1, 4, 16, 101])
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--quick', action='store_true', help='small images, one round, no '
                    'files written (a check, not figures)')
    ap.add_argument('--errors-only', action='store_true', help='re-run only the error '
                    'against strands (1 and 4 dogs) and replace that section of crowd.md')
    ap.add_argument('--child', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        a = json.loads(args.child)
        out = (error_child(*a[1:]) if a[0] == 'error' else hairs_per_dog() if a[0] == 'hairs'
               else child(*a))
        print(json.dumps(out))
        return
    if args.errors_only:
        set_up()
        errors = [run_child('error', c, (480, 270), 256) for c in (1, 4)]
        path = os.path.join(RESULTS, 'crowd.md')
        with open(path) as f:
            kept = f.read().split(ERRORS_HEADING)[0].rstrip('\n').splitlines()
        write_report('crowd.md', kept + error_lines(errors, rerun=True))
        return
    res, spp = ((240, 135), 4) if args.quick else ((960, 540), 16)
    rounds = 1 if args.quick else args.rounds
    results = {}
    # fake fur and the layer: alternating rounds, medians
    set_up()  # the machine line names the variant
    for _ in range(rounds):
        for count in args.counts:
            for mode in ('fake fur', 'fake fur + layer'):
                if mode == 'fake fur + layer' and count > LAYER_MAX:
                    continue
                results.setdefault((mode, count), []).append(
                    run_child(mode, count, res, spp))
                print(mode, count, results[(mode, count)][-1], flush=True)
    for count in DISTINCT if not args.quick else DISTINCT[:2]:
        results[('a coat per dog', count)] = [run_child('a coat per dog', count, res, spp)]
        print('a coat per dog', count, results[('a coat per dog', count)][-1], flush=True)
    for count in (c for c in args.counts if c <= HYBRID_MAX):
        mode = 'hybrid, a coat per dog'
        results[(mode, count)] = [run_child(mode, count, res, spp)]
        print(mode, count, results[(mode, count)][-1], flush=True)
    # strands: while the memory that a line through the runs so far predicts fits
    free = available_gb()
    fitted, skipped = [], []
    for count in args.counts:
        for mode in ('strands', 'one groom, instanced'):
            if mode == 'strands' and len(fitted) >= 2:
                (c0, g0), (c1, g1) = fitted[-2:]
                predicted = g1 + (g1 - g0) / (c1 - c0) * (count - c1)
                if predicted > 0.8 * free:
                    skipped.append((count, predicted))
                    continue
            r = run_child(mode, count, res, spp)
            results[(mode, count)] = [r]
            if mode == 'strands':
                fitted.append((count, r['peak_gb']))
            print(mode, count, r, flush=True)
    errors = [run_child('error', c, (480, 270) if not args.quick else (120, 68),
                        256 if not args.quick else 8)
              for c, _ in fitted if c <= 4]
    per_dog = run_child('hairs')
    lines = report(results, args.counts, skipped, fitted, errors, free, res, spp, rounds,
                   per_dog)
    if args.quick:
        print('\n'.join(lines))
        return
    write_report('crowd.md', lines)
    plot(results, args.counts, skipped, per_dog, os.path.join(RESULTS, 'crowd.png'))
    picture(os.path.join(RESULTS, 'crowd_render.png'), 64)


def med(rs, key):
    return statistics.median(r[key] for r in rs) if rs and key in rs[0] else None


def report(results, counts, skipped, fitted, errors, free, res, spp, rounds, per_dog):
    lines = ['# A hundred and one Dachshunds: a crowd with fake fur and with strands', '',
             f'{machine()}. Generated by `benchmarks/crowd.py`: scenes/crowd.py at '
             f'{res[0]}x{res[1]}, {spp} spp, path depth 4; each configuration in a fresh '
             f'process; fake fur and the layer in {rounds} alternating rounds (medians), '
             'strands once. Set-up: everything before the first render; first render: '
             'with the kernels\' compile (its part in brackets); render: the median of 2 '
             'renders after it. The coat: hairs 0.3 long, radii 4e-4 / 2e-4, D = 6000 per '
             f'unit area thinned on the belly and legs: {per_dog:,.0f} hairs a dog.', '',
             '| dogs | hairs | method | strands | geometry | peak memory | set-up | '
             'first render (compile) | render | render / one dog\'s |',
             '|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|']
    for mode in MODES:
        one = results.get((mode, counts[0]))
        base = med(one, 'render_s') if one else None
        for count in counts:
            rs = results.get((mode, count))
            if not rs:
                continue
            n = med(rs, 'strands')
            lines.append(
                f'| {count} | {per_dog * count:,.0f} | {mode} | '
                f'{"" if n is None else f"{n:,.0f}"} | {med(rs, "geometry_mb"):,.1f} MB | '
                f'{med(rs, "peak_gb"):.2f} GB | {med(rs, "setup_s"):.1f} s | '
                f'{med(rs, "first_s"):.1f} s ({med(rs, "compile_s"):.1f} s) | '
                f'{med(rs, "render_s"):.2f} s | {med(rs, "render_s") / base:.2f}x |')
    for count, predicted in skipped:
        lines.append(f'| {count} | {per_dog * count:,.0f} | strands | not run | | '
                     f'{predicted:.1f} GB (extrapolated) | | | | |')
    for mode, most in (('fake fur + layer', LAYER_MAX), ('hybrid, a coat per dog', HYBRID_MAX)):
        ran = sorted(c for (m, c) in results if m == mode)
        for count in (c for c in counts if c > most and len(ran) >= 2):
            (c0, c1) = ran[-2:]
            k0, k1 = (med(results[(mode, c)], 'compile_s') for c in (c0, c1))
            lines.append(f'| {count} | {per_dog * count:,.0f} | {mode} | | | | | not run: '
                         f'compile about {k1 + (k1 - k0) / (c1 - c0) * (count - c1):.0f} s '
                         '(extrapolated) | | |')
    lines += ['', f'Strands stop where a line through the peak memory of the counts that '
              f'ran predicts more than 80 % of the {free:.1f} GB free at the start: '
              + (', '.join(f'{c} dogs ({p:.1f} GB)' for c, p in skipped) or 'none') + '.']
    if len(fitted) >= 2:
        (c0, g0), (c1, g1) = fitted[-2:]
        slope = (g1 - g0) / (c1 - c0)
        fits = int((24.0 - g1) / slope + c1) if slope > 0 else None
        lines.append(f'At {slope:.2f} GB a dog ({slope / per_dog * 2 ** 30:.0f} bytes a '
                     f'strand), strands of this coat fill 24 GB at about {fits} dogs '
                     f'({fits * per_dog / 1e6:,.0f} M strands), extrapolated.')
    lines += ['', '## A coat per dog: what tracing every BSDF costs', '',
              'The same crowd with one fakefur BSDF per dog (meshes of their own): Dr.Jit '
              'traces a Python BSDF\'s methods for every instance a call can reach.', '',
              '| dogs | coats | first render | of it, compile | render |',
              '|---:|---:|---:|---:|---:|']
    for count in DISTINCT:
        rs = results.get(('a coat per dog', count))
        if rs:
            lines.append(f'| {count} | {count} | {med(rs, "first_s"):.1f} s | '
                         f'{med(rs, "compile_s"):.1f} s | {med(rs, "render_s"):.2f} s |')
    return lines + (error_lines(errors) if errors else [])


ERRORS_HEADING = '## Fake fur against the strands of the same crowd'


def error_lines(errors, rerun=False):
    """The error section of crowd.md; ``rerun``: written by --errors-only, after the rest."""
    lines = ['', ERRORS_HEADING, '',
             'Mean CIEDE2000 over the dogs (eroded by 2 pixels), 480x270, 256 spp each, '
             'path depth 32; the mean luminance of fake fur over the strands\'.'
             + (f' Re-run alone (`--errors-only`, {machine()}) after the model changed; the '
                'tables above are from the last full run.' if rerun else ''), '',
             '| dogs | strands | pixels | CIEDE2000 | luminance / strands |',
             '|---:|---:|---:|---:|---:|']
    for e in errors:
        lines.append(f'| {e["count"]} | {e["strands"]:,} | {e["pixels"]:,} | '
                     f'{e["ciede2000"]:.2f} | {e["luminance_ratio"]:.3f} |')
    return lines


def plot(results, counts, skipped, per_dog, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for mode in MODES:
        pts = [(c, results[(mode, c)]) for c in counts if (mode, c) in results]
        if not pts:
            continue
        cs = [c for c, _ in pts]
        for ax, key in zip(axes, ('peak_gb', 'setup_s', 'render_s')):
            ax.plot(cs, [med(r, key) for _, r in pts], 'o-', label=mode)
    if skipped:
        (c, g) = skipped[-1]
        axes[0].plot([c], [g], 'x', color='k', label='strands, extrapolated')
    for ax, title in zip(axes, ('peak memory (GB)', 'set-up (s)', 'render, 16 spp (s)')):
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel('dogs')
        ax.set_title(title)
        top = ax.secondary_xaxis('top', functions=(lambda d: d * per_dog / 1e6,
                                                   lambda h: h * 1e6 / per_dog))
        top.set_xlabel('hairs (millions)')
    axes[0].axhline(24, color='grey', lw=0.8, ls='--')
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == '__main__':
    main()
