"""Where the fur layer's cost goes, call by call: the shell's BSDF against the coat's.

The Dachshund as speed_vs_error.py compares it with strands (single scattering,
curved skin, the layer). Camera rays (JITTER jittered rays in each pixel, a pixel's
rays side by side as Mitsuba's render orders its samples) that meet both the shell
and the skin: on the same rays, the time of the shell's ``eval``, ``pdf`` and
``sample`` (what ``volpath`` calls at each shading event, each one following the ray
to the skin through the layer: the coat there, the outline's hair), and of
``eval_pdf``, against the coat's at the skin point, and of the trace that finds the
shell against the one that finds the skin; and how far the shell's walk over the
skin's faces takes these rays (the rest are traced). The BSDFs are called through a BSDF pointer (Mitsuba's virtual call, as in a
render, where the outline's work is a branch that only packets with an outline lane
run). Medians of ``--runs`` calls on new directions and samples, coat and shell in
turn, and of their ratio in each turn, after a warm-up call (the kernels compiled);
the time of the kernel alone (each call is traced first: Mitsuba traces the BSDFs
once per render, layer_cost.py's fixed cost). Whole renders: layer_cost.py (on the
2-core machine of 2026-12-15 their timings varied by 20-30 % from run to run; these
ratios by about 0.1). Writes benchmarks/results/layer_calls.md.

    .venv/bin/python benchmarks/investigations/layer_calls.py [--runs 15]
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/

from common import machine, set_up, write_report

JITTER = 16
PACKET = 16  # lanes of an AVX-512 packet in Dr.Jit's LLVM backend


def camera_rays(mi, sensor, rng, count):
    """count jittered camera rays in each pixel of the sensor's film, a pixel's side by
    side."""
    w, h = (int(c) for c in sensor.film().crop_size())
    x, y = (np.repeat(c.ravel(), count) for c in np.meshgrid(np.arange(w), np.arange(h)))
    u = rng.random((4, len(x)))
    pos = np.stack([(x + u[0]) / w, (y + u[1]) / h]).astype(np.float32)
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(pos), mi.Point2f(u[2:].astype(np.float32)))
    return ray


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--runs', type=int, default=15)
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f'--runs must be at least 1, got {args.runs}')
    mi = set_up('llvm_ad_rgb')
    import drjit as dr
    import fakefur_mi
    from fakefur_mi.plugins.fakefur_shell import STEEP, WALK
    from cases import dachshund_case, layer_scene, single
    scene = fakefur_mi.load_dict(layer_scene(single(dachshund_case(mi))))
    shell = next(s for s in scene.shapes() if s.id().endswith('_shell'))
    skin = next(s for s in scene.shapes() if s.id() == 'dog')
    shell_scene = mi.load_dict({'type': 'scene', 'shell': shell})
    skin_scene = mi.load_dict({'type': 'scene', 'skin': skin})
    rng = np.random.default_rng(0)
    ray = camera_rays(mi, scene.sensors()[0], rng, JITTER)
    on_shell, on_skin = shell_scene.ray_intersect(ray), skin_scene.ray_intersect(ray)
    both = mi.UInt32(np.nonzero(np.array(on_shell.is_valid() & on_skin.is_valid()))[0]
                     .astype(np.uint32))
    si_shell = dr.gather(mi.SurfaceInteraction3f, on_shell, both)
    si_skin = dr.gather(mi.SurfaceInteraction3f, on_skin, both)
    ray = dr.gather(mi.Ray3f, ray, both)
    dr.eval(si_shell, si_skin, ray)
    n = dr.width(both)
    ctx = mi.BSDFContext()
    shell_ptr, coat_ptr = mi.BSDFPtr(shell.bsdf()), mi.BSDFPtr(skin.bsdf())

    def timed(fns, width=n):
        """Medians of each function's kernel time and of their ratio to the first's,
        the functions called in turn in each run (on ``width`` rays)."""
        ts = []
        for k in range(args.runs + 1):
            u = mi.Point2f(rng.random((2, width)).astype(np.float32))
            u1 = mi.Float(rng.random(width).astype(np.float32))
            dr.eval(u, u1)
            run = []
            for fn in fns:
                out = fn(u1, u)  # traced (Python) before the clock starts: the kernel alone
                dr.sync_thread()
                t0 = time.perf_counter()
                dr.eval(out)
                dr.sync_thread()
                run.append(time.perf_counter() - t0)
            ts.append(run)
        ts = np.array(ts[1:])
        return np.median(ts, 0), float(np.median(ts[:, 1] / ts[:, 0]))

    def wo(u):
        return mi.warp.square_to_cosine_hemisphere(u)

    def nudged(u):  # the same rays, new values, so that no call reuses the last one's
        return mi.Ray3f(ray.o + mi.Vector3f(u.x, u.y, 0.0) * 1e-7, ray.d)

    def calls(ptr, si):
        return (lambda u1, u: ptr.eval(ctx, si, wo(u)),
                lambda u1, u: ptr.pdf(ctx, si, wo(u)),
                lambda u1, u: ptr.eval_pdf(ctx, si, wo(u)),
                lambda u1, u: ptr.sample(ctx, si, u1, u))

    bsdf = shell.bsdf()

    def packets(mask):
        """The share of PACKET-lane packets (the rays in their order) with a lane in mask."""
        whole = len(mask) // PACKET * PACKET
        return mask[:whole].reshape(-1, PACKET).any(axis=1).mean()

    def walk_line(si, what):
        """How far the walk over the skin's faces (shell.WALK at most) takes rays that
        meet the shell at si."""
        follow = bsdf.follow(si)
        walked = np.array(bsdf._walk(follow, si.prim_index, mi.Bool(True),
                                     dr.dot(si.n, follow.d) < -STEEP).is_valid())
        return (f'The walk over the skin\'s faces (at most {WALK}) ends on the skin for '
                f'{walked.mean():.1%} of {what}; the rest are traced, and '
                f'{packets(~walked):.1%} of {PACKET}-lane packets have such a ray.')

    def table(rows):
        out = ['| call | the coat at the skin | the shell (the layer) | shell / coat |',
               '|---|---:|---:|---:|']
        for name, (a, b), ratio in rows:
            what = 'the trace (skin / shell)' if name == 'trace' else f'`{name}`'
            out.append(f'| {what} | {a * 1e3:.2f} ms | {b * 1e3:.2f} ms | **{ratio:.2f}x** |')
        return out

    rows = [('trace', *timed([lambda u1, u: skin_scene.ray_intersect(nudged(u)),
                              lambda u1, u: shell_scene.ray_intersect(nudged(u))]))]
    for name, c, s in zip(('eval', 'pdf', 'eval_pdf', 'sample'), calls(coat_ptr, si_skin),
                          calls(shell_ptr, si_shell)):
        rows.append((name, *timed([c, s])))
    lines = ['# The fur layer\'s calls against the coat\'s', '',
             f'{machine()}. Generated by '
             f'`benchmarks/investigations/layer_calls.py`: the Dachshund of '
             'speed_vs_error.py (single scattering, curved skin, the layer). Medians of '
             f'{args.runs} calls through a BSDF pointer, coat and shell in turn, and of the '
             'ratio in each turn. `volpath` calls `eval`, `pdf` and `sample` at each shading '
             'event (`path` calls `eval_pdf` and `sample`).', '',
             '## Camera rays', '',
             f'{n:,} camera rays ({JITTER} jittered in each pixel of 320x160, a pixel\'s side '
             'by side as a render orders its samples) that meet both the shell and the skin.',
             ''] + table(rows) + ['', walk_line(si_shell, 'these rays')]

    # rays as a bounce meets the shell: from all directions, in no order (incoherent)
    count = 2 * n
    target = np.array(shell.sample_position(
        0.0, mi.Point2f(rng.random((2, count)).astype(np.float32))).p).T
    w = rng.normal(size=(count, 3))
    w /= np.linalg.norm(w, axis=1)[:, None]
    size = float(np.linalg.norm(np.array(scene.bbox().extents())))
    some = mi.Ray3f(mi.Point3f((target - w * size).astype(np.float32).T),
                    mi.Vector3f(w.astype(np.float32).T))
    si_any = shell_scene.ray_intersect(some)
    d = si_any.to_world(-si_any.wi)
    entering = np.array(si_any.is_valid() & (dr.dot(si_any.n, d) < 0.0))
    si_any = dr.gather(mi.SurfaceInteraction3f, si_any,
                       mi.UInt32(np.nonzero(entering)[0].astype(np.uint32)))
    dr.eval(si_any)
    _, reach, graze, _ = bsdf._chord(si_any, mi.Bool(True))
    reach, graze = np.array(reach), np.array(graze)
    idx = mi.UInt32(np.nonzero(reach)[0].astype(np.uint32))
    si_out = dr.gather(mi.SurfaceInteraction3f, si_any, idx)
    si_in = skin_scene.ray_intersect(bsdf.follow(si_out))
    dr.eval(si_out, si_in)
    rows = []
    for name, c, s in zip(('eval', 'pdf', 'eval_pdf', 'sample'), calls(coat_ptr, si_in),
                          calls(shell_ptr, si_out)):
        rows.append((name, *timed([c, s], dr.width(idx))))
    reached_eval = rows[0][1][1]
    all_eval = timed([calls(shell_ptr, si_any)[0]] * 2, len(graze))[0][0]
    lines += ['', '## Rays as a bounce meets the shell', '',
              f'{dr.width(idx):,} rays from all directions, in no order (incoherent, as '
              'bounces between parts of the coat are), that enter the shell and reach the '
              'skin.', ''] + table(rows) + [
              '', walk_line(si_out, 'these rays'), '',
              f'Of all {len(graze):,} rays that enter the shell, {graze.mean():.1%} pass the '
              f'skin inside the layer (the outline\'s hair), and {packets(graze):.1%} of '
              f'{PACKET}-lane packets have such a ray and run the outline\'s branch: the '
              f'shell\'s `eval` costs {all_eval / len(graze) * 1e9:.0f} ns a ray over them '
              f'against {reached_eval / dr.width(idx) * 1e9:.0f} ns over those that reach '
              'the skin.']
    write_report('layer_calls.md', lines)


if __name__ == '__main__':
    main()
