"""The fur layer's cost: fake fur with the layer against fake fur alone, at equal spp.

The Dachshund, as shipped (Figure 4: multiple scattering, ``path`` to depth 6) and
as speed_vs_error.py compares it with strands (single scattering, depth 2). Four
configurations each: fake fur with Mitsuba's ``path`` (what a scene without the
layer renders with), fake fur with ``volpath`` (the integrator the layer needs, no
layer: what volpath alone costs), the bare shell (``volpath``: the layer's shell in
the scene and its BSDF called as in a render, but with no chord: the shell answers
every ray from outside with the coat at its own point, so that the rays are those of
fake fur alone, on skin a layer's height out (at 64 spp on Figure 4 its image's mean
was 0.996x fake fur's, in a one-off check on 2026-12-15); what the shell's geometry and calls cost before any of the layer's
work, the floor of any design with a shell under ``volpath``), fake fur with the
layer (``volpath``); Figure 4's
A_h = 0.15 given as hairs 0.3 long (the same coat: the layer needs the length). Every
render runs in a fresh process (Dr.Jit compiles a virtual call over every BSDF
that exists in the process, so a process that has loaded more scenes renders each
of them slower); in it, at each of two sample counts, the median of 3 renders after
a warm-up one, each between ``dr.sync_thread()`` calls (the LLVM backend runs kernels
asynchronously); the configurations alternate, ROUNDS rounds, and the figure is the
median of those. Each render also pays a cost that does not grow with spp (Mitsuba
traces the integrator's Python code, the BSDFs' included, at every ``mi.render``;
the layer's BSDF calls the coat's, so it traces that twice): the table gives the
time at both counts and, from their difference, the cost of a sample, which is what
a converged render pays. Writes benchmarks/results/layer_cost.md.

    .venv/bin/python benchmarks/investigations/layer_cost.py [--rounds 5] [--spp 32 128]
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # benchmarks/

from common import fresh_process_times, machine, render_times, set_up, write_report

CONFIGS = ('fake fur, path', 'fake fur, volpath', 'bare shell, volpath',
           'fake fur + layer, volpath')
SETUPS = ('Figure 4 as shipped (multiple scattering, depth 6)',
          'single scattering, depth 2 (speed_vs_error.py)')


def bare_shell(cls):
    """Give the shell class (of this process only) a chord that ends at the shell: a
    ray from outside is taken to reach the skin there, and the coat is evaluated at
    the shell's own point (no walk, trace or outline)."""
    import drjit as dr

    def chord(self, si, active):
        d = self.follow(si).d  # the ray's direction, as the shell's own chord takes it
        entering = active & (dr.dot(si.n, d) < 0.0)
        return si, entering, entering & False, d
    cls._chord = chord


def dachshund_dict(mi, setup, integrator, shell):
    """The Dachshund of ``setup`` (one of SETUPS) as a dict scene: its integrator of
    type ``integrator`` (the scene's own, ``path``, where None), with ``shell`` the coat
    given the layer."""
    from fakefur_mi.scenes import dachshund
    from cases import dachshund_case, single
    d = dachshund.make_scene('fig4') if setup == SETUPS[0] else \
        single(dachshund_case(mi))['scene']
    key = 'dog'
    if integrator is not None:
        d['integrator'] = dict(d['integrator'], type=integrator)
    d[key] = dict(d[key])
    fur = d[key]['bsdf'] = dict(d[key]['bsdf'])
    if 'hair_area' in fur:  # Figure 4's A_h = 0.15 as hairs 0.3 long (the layer needs l)
        fur.update(length=0.3, radius_base=fur['hair_area'] / 0.3 * 2 / 3,
                   radius_tip=fur['hair_area'] / 0.3 / 3)
        fur.pop('hair_area')
    if shell:
        fur['shell'] = True
    return d


def child(config, setup, counts):
    """At each sample count, render once to compile, then time 3 renders; print the
    median seconds per count as JSON."""
    mi = set_up('llvm_ad_rgb')
    import fakefur_mi
    d = dachshund_dict(mi, setup, 'volpath' if 'volpath' in config else None,
                       'layer' in config or 'shell' in config)
    if 'bare shell' in config:
        bare_shell(fakefur_mi.registry.fakefur_class('fakefur_shell'))
    scene = fakefur_mi.load_dict(d)
    print(json.dumps({str(n): t for n, t in render_times(mi, scene, counts).items()}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--spp', type=int, nargs=2, default=[32, 128])
    ap.add_argument('--child', nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    lo, hi = sorted(args.spp)
    if lo < 1 or lo == hi:
        ap.error(f'--spp needs two different sample counts of at least 1, got {args.spp}')
    if args.child:
        child(args.child[0], args.child[1], (lo, hi))
        return
    times = fresh_process_times(
        [(s, c) for s in SETUPS for c in CONFIGS],
        lambda job: [sys.executable, os.path.abspath(__file__), '--spp', str(lo),
                     str(hi), '--child', job[1], job[0]], args.rounds)
    set_up('llvm_ad_rgb')
    lines = ['# The fur layer\'s cost (the Dachshund, equal spp)', '',
             f'{machine()}. Generated by '
             f'`benchmarks/investigations/layer_cost.py`: the scene\'s 640x320 / '
             f'320x160 at {lo} and {hi} spp, each configuration in a fresh process (median of '
             f'3 renders at each count), configurations alternating, medians of {args.rounds} '
             f'rounds. "Per sample": the difference of the two times over {hi - lo} spp (what '
             'a converged render pays; the rest of a render\'s time is the integrator\'s '
             'tracing, once per render).', '',
             '| scene | spp | fake fur, path | fake fur, volpath | bare shell, volpath '
             '| fake fur + layer, volpath | layer vs fake fur (path) '
             '| layer vs fake fur (volpath) | bare shell vs fake fur (path) |',
             '|---|---|---:|---:|---:|---:|---:|---:|---:|']
    for s in SETUPS:
        m = {(c, n): times[(s, c)][n] for c in CONFIGS for n in (lo, hi)}
        rows = [(str(n), [m[(c, n)] for c in CONFIGS], ' s') for n in (lo, hi)]
        rows.append((f'per sample ({lo} to {hi})',
                     [(m[(c, hi)] - m[(c, lo)]) / (hi - lo) * 1e3 for c in CONFIGS], ' ms'))
        for label, t, unit in rows:
            lines.append(f'| {s} | {label} | {t[0]:.3f}{unit} | {t[1]:.3f}{unit} | '
                         f'{t[2]:.3f}{unit} | {t[3]:.3f}{unit} | **{t[3] / t[0]:.2f}x** | '
                         f'{t[3] / t[1]:.2f}x | {t[2] / t[0]:.2f}x |')
    write_report('layer_cost.md', lines)


if __name__ == '__main__':
    main()
