"""Noise per sample: fake fur against a diffuse surface of the same mean brightness.

The Figure 4 Dachshund (its camera and lights) at density 10, rendered at 1 spp many
times with independent seeds: the relative variance per pixel (variance over the
renders / the mean squared), averaged over the dog's pixels, for the fakefur coat and
for a `diffuse` dog whose reflectance gives the same mean brightness; and the time per
sample of each (medians of alternating renders). Printed as ratios, fakefur / diffuse,
with the multiple-scattering default and with Goldman's single scattering. The times are
medians of renders alternating between the two dogs.

    .venv/bin/python benchmarks/variance.py [--renders N] [--res WxH]
"""

import argparse
import statistics
import time

import numpy as np

from common import machine, set_up


def dog_scene(mi, bsdf, res):
    from fakefur_mi.scenes import dachshund
    d = dachshund.make_scene('fig4', density=10.0)
    if bsdf is not None:
        d['dog']['bsdf'] = bsdf
    d['sensor']['film']['width'], d['sensor']['film']['height'] = res
    d['sensor']['film']['rfilter'] = {'type': 'box'}
    return d


def dog_mask(mi, res):
    d = dog_scene(mi, None, res)
    del d['floor']
    d['integrator'] = {'type': 'aov', 'aovs': 'd:depth'}
    return np.array(mi.render(mi.load_dict(d), spp=4))[..., 0] > 0


def stats(mi, scene, mask, renders):
    imgs = np.stack([np.array(mi.render(scene, spp=1, seed=1000 + k))[..., :3].mean(axis=2)
                     for k in range(renders)])
    mean = imgs.mean(axis=0)
    var = imgs.var(axis=0, ddof=1)
    rel = var[mask] / np.maximum(mean[mask], 1e-6) ** 2
    return float(np.mean(rel)), float(mean[mask].mean())


def frame_times(mi, scenes, renders):
    """Median time per 1-spp frame of each scene, renders alternating between them."""
    import drjit as dr
    times = [[] for _ in scenes]
    for k in range(renders + 2):
        for i, scene in enumerate(scenes):
            t0 = time.perf_counter()
            dr.eval(mi.render(scene, spp=1, seed=5000 + k))
            if k >= 2:
                times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--renders', type=int, default=64)
    ap.add_argument('--res', default='320x160')
    ap.add_argument('--variant', default='llvm_ad_rgb')
    args = ap.parse_args()
    res = tuple(int(x) for x in args.res.split('x'))
    mi = set_up(args.variant)
    from fakefur_mi.scenes import dachshund
    mask = dog_mask(mi, res)
    print(f'machine: {machine()}; {res[0]}x{res[1]}, {args.renders} renders of 1 spp, '
          f'{int(mask.sum())} dog pixels')
    for ms in (True, False):
        fur = dog_scene(mi, None, res)
        fur['dog']['bsdf']['multiple_scattering'] = ms
        fur_scene = mi.load_dict(fur)
        ref = np.array(mi.render(fur_scene, spp=64, seed=1))[..., :3].mean(axis=2)
        target = ref[mask].mean()
        refl = 0.5
        for _ in range(2):  # a diffuse dog of the same mean brightness
            diff = mi.load_dict(dog_scene(mi, {'type': 'diffuse', 'reflectance': refl}, res))
            got = np.array(mi.render(diff, spp=64, seed=2))[..., :3].mean(axis=2)[mask].mean()
            refl = float(np.clip(refl * target / got, 0.01, 0.99))
        diff = mi.load_dict(dog_scene(mi, {'type': 'diffuse', 'reflectance': refl}, res))
        rv_f, m_f = stats(mi, fur_scene, mask, args.renders)
        rv_d, m_d = stats(mi, diff, mask, args.renders)
        t_f, t_d = frame_times(mi, (fur_scene, diff), args.renders)
        label = 'multiple scattering (default)' if ms else 'single scattering'
        print(f'{label}: relative variance fakefur {rv_f:.3f} (mean {m_f:.4f}), diffuse '
              f'{rv_d:.3f} (mean {m_d:.4f}, reflectance {refl:.3f}): ratio {rv_f / rv_d:.2f}; '
              f'time per 1-spp frame {1e3 * t_f:.1f} ms vs {1e3 * t_d:.1f} ms: '
              f'ratio {t_f / t_d:.2f}')
    del dachshund


if __name__ == '__main__':
    main()
