"""Cost of fakefur against Mitsuba's built-in diffuse BSDF on the same scene.

A sphere under a directional and an ambient (constant) light, 256x256, 64 spp,
path integrator. Each configuration renders in a fresh process: Dr.Jit traces every
BSDF that exists in the process into each call on BSDFs (a diffuse scene rendered
beside a fakefur one pays for tracing fakefur's Python code too: +13-22 ms a render
here, 5 % of it), and how it runs that call depends on how many exist: with one, a
direct call that runs for every packet of lanes (a fakefur sphere alone in its process
took 1.8x the time it took beside a second, unused BSDF; Mitsuba's principled BSDF,
1.14x), which is why the coat keeps a ``null`` BSDF alive itself
(fakefur_mi.bsdfs.fakefur.keep_a_second_bsdf). So each BSDF is timed both ways: alone,
and beside an unused ``diffuse`` (as a scene with a floor has one). In each process a
warm-up render (kernels compiled), then 3 renders, each between ``dr.sync_thread()``
calls; the configurations alternate, RUNS rounds. The script prints the median time
of each and the ratios fakefur / diffuse.

    python benchmarks/overhead.py [--variant llvm_ad_rgb] [--runs 7] [--spp 64]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

from common import HERE, machine, render_times, sphere_scene

CONFIGS = ('diffuse', 'fakefur', 'diffuse, beside another BSDF',
           'fakefur, beside another BSDF')
BSDFS = {'diffuse': {'type': 'diffuse',
                     'reflectance': {'type': 'rgb', 'value': [0.6, 0.3, 0.2]}},
         'fakefur': {'type': 'fakefur', 'tangent': [1, 1, 3]}}


def scene(bsdf, res, spp):
    return sphere_scene(bsdf, res, spp, lights={
        'sun': {'type': 'directional', 'direction': [-1, -1, -1], 'irradiance': 3.0},
        'sky': {'type': 'constant', 'radiance': 0.3}})


def child(args):
    """Load one BSDF's scene, render once to compile, then 3 times: print the median."""
    import mitsuba as mi
    mi.set_variant(args.variant)
    import fakefur_mi  # noqa: F401  (registers fakefur)
    name, _, beside = args.child.partition(', ')
    other = mi.load_dict({'type': 'diffuse'}) if beside else None  # noqa: F841 (kept)
    s = mi.load_dict(scene(BSDFS[name], args.res, args.spp))
    t = render_times(mi, s, [args.spp])[args.spp]
    print(json.dumps({'time': t, 'machine': machine()}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--variant', default='llvm_ad_rgb')
    ap.add_argument('--runs', type=int, default=7)
    ap.add_argument('--spp', type=int, default=64)
    ap.add_argument('--res', type=int, default=256)
    ap.add_argument('--child', choices=CONFIGS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    for name in ('runs', 'spp', 'res'):
        if getattr(args, name) < 1:
            ap.error(f'--{name} must be at least 1, got {getattr(args, name)}')
    if args.child:
        child(args)
        return
    times = {k: [] for k in CONFIGS}
    for _ in range(args.runs):
        for k in CONFIGS:
            out = subprocess.run([sys.executable, os.path.join(HERE, 'overhead.py'),
                                  '--variant', args.variant, '--spp', str(args.spp),
                                  '--res', str(args.res), '--child', k],
                                 check=True, capture_output=True, text=True).stdout
            got = json.loads(out.strip().splitlines()[-1])
            times[k].append(got['time'])
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f'machine: {got["machine"]}; {args.res}x{args.res}, {args.spp} spp, {args.runs} '
          'alternating rounds, each BSDF in a fresh process (median of 3 renders)')
    for k in CONFIGS:
        print(f'{k:29s} median {med[k] * 1000:8.1f} ms  (min {min(times[k]) * 1000:.1f}, '
              f'max {max(times[k]) * 1000:.1f})')
    print(f'ratio fakefur / diffuse, each alone: {med["fakefur"] / med["diffuse"]:.3f}')
    print('ratio fakefur / diffuse, each beside another BSDF: '
          f'{med[CONFIGS[3]] / med[CONFIGS[2]]:.3f}')


if __name__ == '__main__':
    main()
