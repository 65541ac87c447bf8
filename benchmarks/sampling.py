"""Does fakefur's highlight sampling pay off? Error at equal spp against cosine sampling.

Renders a glossy fake-fur sphere (K_s = 0.8, p = 100, dense coat) under a
constant environment, lit only by that environment, so that the estimate
depends on BSDF sampling (combined by MIS with the emitter's uniform sampling).
Two samplers of the same BSDF: fakefur's own mixture (cosine lobe + highlight
cone) and a cosine lobe alone, a subclass defined here for the comparison. A
reference is rendered at high spp with the mixture; the script prints, at each
spp, the median over seeds of the relative RMSE of each sampler, their ratio,
and the time per render.

    python benchmarks/sampling.py [--variant llvm_ad_rgb] [--spp 4 16 64] [--seeds 5]
"""

import argparse
import statistics
import time

import drjit as dr
import mitsuba as mi
import numpy as np

from common import machine, sphere_scene

FUR = {'type': 'fakefur', 'ks': 0.8, 'kd': 0.2, 'exponent': 100.0, 'density': 20.0,
       'hair_area': 0.3, 'tangent': [0, 1, 0.4], 'tangent_space': 'world'}


def make_cosine_class():
    import fakefur_mi
    base = fakefur_mi.fakefur_class()

    class CosineOnly(base):
        """fakefur's eval with cosine-hemisphere sampling only."""

        def pdf(self, ctx, si, wo, active=True):
            return dr.select((si.wi.z > 0) & (wo.z > 0), mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs.pdf = self.pdf(ctx, si, bs.wo, active)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            f = self.eval(ctx, si, bs.wo, active)
            ok = bs.pdf > 0
            return bs, dr.select(ok, f / dr.select(ok, bs.pdf, 1.0), 0.0)

    mi.register_bsdf('fakefur_cosine', lambda props: CosineOnly(props))


def scene(bsdf_type, res):
    bsdf = dict(FUR, type=bsdf_type)
    return mi.load_dict(sphere_scene(bsdf, res, spp=4, max_depth=2,
                                     lights={'sky': {'type': 'envmap',
                                                     'bitmap': sky_bitmap()}}))


def sky_bitmap():
    """A sky with a bright band (a soft key light), so that the highlight shows."""
    h, w = 64, 128
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(w) + 0.5) / w * 2 * np.pi
    th, ph = np.meshgrid(theta, phi, indexing='ij')
    band = np.exp(-((th - 2.1) / 0.15) ** 2) * np.exp(-((ph - 5.7) / 0.3) ** 2)
    img = 0.2 + 8.0 * band
    return mi.Bitmap(np.repeat(img[..., None], 3, axis=2).astype(np.float32))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--variant', default='llvm_ad_rgb')
    ap.add_argument('--spp', type=int, nargs='+', default=[4, 16, 64])
    ap.add_argument('--seeds', type=int, default=5)
    ap.add_argument('--res', type=int, default=128)
    ap.add_argument('--ref-spp', type=int, default=4096)
    args = ap.parse_args()
    mi.set_variant(args.variant)
    import fakefur_mi  # noqa: F401
    make_cosine_class()
    scenes = {'mixture': scene('fakefur', args.res), 'cosine': scene('fakefur_cosine', args.res)}
    t0 = time.perf_counter()
    ref = np.array(mi.render(scenes['mixture'], spp=args.ref_spp, seed=10 ** 6))
    t_ref = time.perf_counter() - t0
    norm = np.sqrt(np.mean(ref ** 2))
    print(f'machine: {machine()}; {args.res}x{args.res}; reference {args.ref_spp} spp '
          f'({t_ref:.1f} s)')
    print(f'{"spp":>5} {"mixture rRMSE":>14} {"cosine rRMSE":>13} {"cosine/mixture":>15} '
          f'{"t mixture":>10} {"t cosine":>9}')
    for spp in args.spp:
        err = {k: [] for k in scenes}
        tim = {k: [] for k in scenes}
        for seed in range(args.seeds):
            for k, s in scenes.items():
                t0 = time.perf_counter()
                img = np.array(mi.render(s, spp=spp, seed=seed))
                tim[k].append(time.perf_counter() - t0)
                err[k].append(np.sqrt(np.mean((img - ref) ** 2)) / norm)
        m = {k: statistics.median(v) for k, v in err.items()}
        t = {k: statistics.median(v) for k, v in tim.items()}
        print(f'{spp:5d} {m["mixture"]:14.4f} {m["cosine"]:13.4f} '
              f'{m["cosine"] / m["mixture"]:15.2f} {t["mixture"]:9.3f}s {t["cosine"]:8.3f}s')


if __name__ == '__main__':
    main()
