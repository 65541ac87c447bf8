"""EXR regression renders of every shipped scene against tests/references/.

The tolerance comes from the Monte Carlo noise measured when the references
were made (see tests/regression.py). A failure writes the render and a picture
of its z-scores to tests/failures/ (red: too bright, blue: too dark, 1 sigma
per 25 levels) and names them; regenerate the references with
``.venv/bin/python tests/regression.py`` only after a change meant to alter images.
"""

import os

import numpy as np
import pytest

import regression as R
from conftest import set_variant_or_skip

FAILURES = os.path.join(R.HERE, 'failures')


def write_failure(name, variant, test, comp):
    from fakefur_mi.images import write_exr, write_png
    os.makedirs(FAILURES, exist_ok=True)
    stem = os.path.join(FAILURES, f'{name}_{variant}')
    write_exr(stem + '_render.exr', test.astype(np.float32), {'scene': name})
    z = comp['z'].mean(axis=2)
    img = np.zeros(z.shape + (3,), np.uint8)
    img[..., 0] = np.clip(z * 25, 0, 255)
    img[..., 2] = np.clip(-z * 25, 0, 255)
    write_png(stem + '_diff.png', img)
    return stem


@pytest.mark.parametrize('variant', ['llvm_ad_rgb', 'scalar_rgb', 'cuda_ad_rgb'])
@pytest.mark.parametrize('name', R.SCENES)
def test_scene_matches_reference(name, variant):
    set_variant_or_skip(variant)
    ref, sigma, sigma_block, header = R.load_reference(name)
    spp, crop = R.TEST_SPP[variant], R.TEST_CROP.get(variant)
    ref, sigma, sigma_block, sigma_mean = R.cropped(ref, sigma, sigma_block,
                                                    header['fakefur_sigma_mean'], crop)
    test = R.render(name, spp, R.SEED, crop)
    assert test.shape == ref.shape and np.all(np.isfinite(test)), 'NaN or Inf in the render'
    c = R.compare(test, ref, sigma, sigma_block, sigma_mean, spp, header['fakefur_ref_spp'])
    summary = (f'{name} [{variant}, {spp} spp{", cropped" if crop else ""}]: worst pixel {c["worst"]} z = '
               f'{c["worst_z"]:.2f}, mean |error| {c["mean_abs_err"]:.4g}, mean z^2 '
               f'{c["mean_z2"]:.2f}, worst 8x8 block z = {c["worst_block_z"]:.2f}, image '
               f'mean z = {c["mean_z"]:.2f} (relative {c["mean_rel_err"]:.2%})')
    print(summary)
    ok = (c['mean_z2'] < 1.6 and c['frac_over_6'] <= 1e-3 and c['worst_block_z'] < 6.0
          and abs(c['mean_z']) < 5.0)
    if not ok:
        stem = write_failure(name, variant, test, c)
        pytest.fail(f'{summary}; see {stem}_render.exr and {stem}_diff.png')


@pytest.mark.parametrize('name', R.SCENES)
def test_scene_renders_sane(variant_llvm_ad_rgb, name):
    """Each shipped scene loads, renders finite, and is neither black nor blown out."""
    img = R.render(name, 4, 0)
    assert np.all(np.isfinite(img)) and np.all(img >= 0)
    assert 0.05 < img.mean() < 1.0
    assert np.mean(img > 1.0) < 0.05
