"""Cost of fakefur against Mitsuba's built-in diffuse BSDF on the same scene.

A sphere under a directional and an ambient (constant) light, 256x256, 64 spp,
path integrator. Both scenes are loaded once and warmed up (kernels compiled),
then rendered alternately; the script prints the median time of each and the
ratio fakefur / diffuse.

    python benchmarks/overhead.py [--variant llvm_ad_rgb] [--runs 7] [--spp 64]
"""

import argparse
import statistics
import time

import drjit as dr
import mitsuba as mi

from common import machine, sphere_scene


def scene(bsdf, res, spp):
    return sphere_scene(bsdf, res, spp, lights={
        'sun': {'type': 'directional', 'direction': [-1, -1, -1], 'irradiance': 3.0},
        'sky': {'type': 'constant', 'radiance': 0.3}})


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--variant', default='llvm_ad_rgb')
    ap.add_argument('--runs', type=int, default=7)
    ap.add_argument('--spp', type=int, default=64)
    ap.add_argument('--res', type=int, default=256)
    args = ap.parse_args()
    mi.set_variant(args.variant)
    import fakefur_mi  # noqa: F401  (registers fakefur)

    scenes = {
        'diffuse': mi.load_dict(scene({'type': 'diffuse',
                                       'reflectance': {'type': 'rgb', 'value': [0.6, 0.3, 0.2]}},
                                      args.res, args.spp)),
        'fakefur': mi.load_dict(scene({'type': 'fakefur', 'tangent': [1, 1, 3]},
                                      args.res, args.spp)),
    }
    times = {k: [] for k in scenes}
    for k, s in scenes.items():  # warm-up: compile and cache the kernels
        dr.eval(mi.render(s, seed=0))
    for run in range(args.runs):
        for k, s in scenes.items():
            dr.sync_thread()
            t0 = time.perf_counter()
            img = mi.render(s, seed=run + 1)
            dr.eval(img)
            dr.sync_thread()
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f'machine: {machine()}; {args.res}x{args.res}, {args.spp} spp, {args.runs} '
          'alternating runs')
    for k in scenes:
        print(f'{k:8s} median {med[k] * 1000:8.1f} ms  (min {min(times[k]) * 1000:.1f}, '
              f'max {max(times[k]) * 1000:.1f})')
    print(f'ratio fakefur / diffuse: {med["fakefur"] / med["diffuse"]:.3f}')


if __name__ == '__main__':
    main()
