"""Regression renders of the shipped scenes: settings, rendering, references.

A reference (tests/references/SCENE.exr) holds, for a small render of the
scene (RES, the scene's own camera and lights), the converged image ``RGB``
(REF_SPP samples per pixel) and the Monte Carlo noise of a SIGMA_SPP render,
measured as the standard deviation over SIGMA_RENDERS independent renders: per
pixel (``sigma.RGB``), per BLOCK x BLOCK block of pixels (``sigma_block.RGB``,
each pixel holding its block's value) and of the image mean (header
``fakefur_sigma_mean``). A test render at ``spp`` is compared at each of the
three scales by z = (test - ref) / s, where s^2 = sigma^2 SIGMA_SPP (1 / spp +
1 / REF_SPP): noise scales as 1 / sqrt(spp). The blocks and the mean catch
small shifts that per-pixel noise hides; the pixels catch local artefacts.

Regenerate the references (after a change that is meant to change the images):

    .venv/bin/python tests/regression.py
"""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCENES = ['dachshund_fig4', 'dachshund_fig5', 'dachshund_fig6', 'dachshund_closeup',
          'dachshund_backlit']
RES = (96, 64)
REF_SPP = 4096
SIGMA_SPP = 16
SIGMA_RENDERS = 24
SIGMA_FLOOR = 1e-4  # pixels without noise (the sky) still need a scale
BLOCK = 8
TEST_SPP = {'llvm_ad_rgb': 16, 'cuda_ad_rgb': 16, 'scalar_rgb': 4}
# The scalar variant calls Python once per ray (~55x slower): it renders the centre
# quarter of the film, (offset x, y), (width, height), whole blocks of BLOCK pixels
TEST_CROP = {'scalar_rgb': ((24, 16), (48, 32))}
SEED = 7


def scene_path(name):
    return os.path.join(ROOT, 'scenes', name + '.xml')


def reference_path(name):
    return os.path.join(HERE, 'references', name + '.exr')


def render(name, spp, seed, crop=None):
    """The scene at RES, spp samples per pixel, in the active variant (numpy HxWx3);
    with ``crop`` ((x, y), (width, height)) only that window of the film."""
    import mitsuba as mi
    import fakefur_mi  # noqa: F401
    from fakefur_mi.scene import set_resolution
    scene = mi.load_file(scene_path(name))
    set_resolution(scene, RES)
    if crop:
        params = mi.traverse(scene.sensors()[0])
        params['film.crop_offset'] = mi.ScalarPoint2u(crop[0])
        params['film.crop_size'] = mi.ScalarVector2u(crop[1])
        params.update()
    return np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)[..., :3]


def cropped(ref, sigma, sigma_block, sigma_mean, crop):
    """The reference's arrays in the window ``crop`` (whole blocks), and the sigma of
    the window's mean from its blocks' (blocks taken as independent)."""
    if not crop:
        return ref, sigma, sigma_block, sigma_mean
    (x, y), (w, h) = crop
    assert x % BLOCK == y % BLOCK == w % BLOCK == h % BLOCK == 0, crop
    window = (slice(y, y + h), slice(x, x + w))
    blocks = sigma_block[y // BLOCK:(y + h) // BLOCK, x // BLOCK:(x + w) // BLOCK]
    # the mean over channels, whose noise comes from the same paths: their sigmas add
    grey = blocks.mean(axis=2)
    return ref[window], sigma[window], blocks, float(np.sqrt(np.sum(grey ** 2)) / grey.size)


def block_means(img):
    h, w = img.shape[0] // BLOCK, img.shape[1] // BLOCK
    return img[:h * BLOCK, :w * BLOCK].reshape(h, BLOCK, w, BLOCK, -1).mean(axis=(1, 3))


def make_reference(name):
    runs = np.stack([render(name, SIGMA_SPP, 1000 + k) for k in range(SIGMA_RENDERS)])
    sigma = runs.std(axis=0, ddof=1)
    sigma_block = np.stack([block_means(r) for r in runs]).std(axis=0, ddof=1)
    sigma_mean = float(runs.mean(axis=(1, 2, 3)).std(ddof=1))
    ref = render(name, REF_SPP, 999)
    from fakefur_mi.images import write_exr
    write_exr(reference_path(name), ref, {'scene': name, 'ref_spp': REF_SPP,
                                          'sigma_spp': SIGMA_SPP,
                                          'sigma_renders': SIGMA_RENDERS,
                                          'sigma_mean': sigma_mean},
              layers={'sigma': sigma,
                      'sigma_block': np.kron(sigma_block, np.ones((BLOCK, BLOCK, 1)))})


def load_reference(name):
    """(reference image, per-pixel sigma, per-block sigma (blocks), header)."""
    import OpenEXR
    f = OpenEXR.File(reference_path(name))
    ch = f.channels()
    block = ch['sigma_block.RGB'].pixels.astype(np.float64)[::BLOCK, ::BLOCK]
    return (ch['RGB'].pixels.astype(np.float64), ch['sigma.RGB'].pixels.astype(np.float64),
            block, f.header())


def compare(test, ref, sigma, sigma_block, sigma_mean, spp, ref_spp):
    """z-scores of a test render against the reference, at three scales."""
    scale = np.sqrt(SIGMA_SPP / spp + SIGMA_SPP / ref_spp)
    z = (test - ref) / np.maximum(sigma * scale, SIGMA_FLOOR)
    zb = (block_means(test) - block_means(ref)) / np.maximum(sigma_block * scale,
                                                             SIGMA_FLOOR)
    zm = (test.mean() - ref.mean()) / max(sigma_mean * scale, 1e-12)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    return {'z': z, 'mean_z2': float(np.mean(z ** 2)), 'worst': worst,
            'worst_z': float(z[worst]), 'frac_over_6': float(np.mean(np.abs(z) > 6)),
            'worst_block_z': float(np.max(np.abs(zb))), 'mean_z': float(zm),
            'mean_abs_err': float(np.mean(np.abs(test - ref))),
            'mean_rel_err': float(abs(test.mean() - ref.mean()) / ref.mean())}


def main():
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    os.makedirs(os.path.join(HERE, 'references'), exist_ok=True)
    for name in (sys.argv[1:] or SCENES):
        make_reference(name)
        print('wrote', reference_path(name))


if __name__ == '__main__':
    main()
