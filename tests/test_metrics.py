"""Image error metrics (fakefur_mi.metrics)."""

import numpy as np

from fakefur_mi import metrics


def test_lab_of_white_and_grey():
    lab = metrics.lab(np.array([[[1.0, 1.0, 1.0], [0.18, 0.18, 0.18]]]))
    assert np.allclose(lab[0, 0], [100, 0, 0], atol=0.05)
    assert abs(lab[0, 1, 0] - 49.5) < 0.2 and np.allclose(lab[0, 1, 1:], 0, atol=0.05)


def test_ciede2000_sharma_pair():
    """Pair 1 of Sharma, Wu and Dalal's CIEDE2000 test data (Delta E00 = 2.0425),
    through the linear sRGB -> Lab path: the metric recovers it from RGB."""
    import colour
    import warnings
    warnings.simplefilter('ignore')
    lab1, lab2 = np.array([50.0, 2.6772, -79.7751]), np.array([50.0, 0.0, -82.7485])
    wp = colour.CCS_ILLUMINANTS['CIE 1931 2 Degree Standard Observer']['D65']
    rgb = [colour.XYZ_to_RGB(colour.Lab_to_XYZ(l, wp), colour.RGB_COLOURSPACES['sRGB'],
                             apply_cctf_encoding=False) for l in (lab1, lab2)]
    d = metrics.ciede2000(np.array(rgb[0])[None, None], np.array(rgb[1])[None, None])
    # the pair lies outside the sRGB gamut; the metric clips negative RGB to 0
    clipped = [np.clip(c, 0, None) for c in rgb]
    expected = colour.delta_E(metrics.lab(clipped[0][None, None]),
                              metrics.lab(clipped[1][None, None]), method='CIE 2000')
    assert abs(d - float(expected.ravel()[0])) < 1e-9
    assert abs(colour.delta_E(lab1, lab2, method='CIE 2000') - 2.0425) < 1e-4


def test_rel_mse_and_mask():
    ref = np.full((2, 2, 3), 0.5)
    test = ref.copy()
    test[0, 0] = 0.6
    expected = (0.1 ** 2 / (0.25 + metrics.EPS)) * 3 / 12
    assert abs(metrics.rel_mse(test, ref) - expected) < 1e-12
    mask = np.array([[False, True], [True, True]])
    assert metrics.rel_mse(test, ref, mask) == 0.0
    assert metrics.ciede2000(test, ref, mask) == 0.0 and metrics.ciede2000(test, ref) > 0


def test_flip_is_zero_for_equal_images():
    img = np.random.default_rng(0).uniform(0, 1, (16, 16, 3))
    f = metrics.flip(img, img)
    assert f is None or f < 1e-6
    g = metrics.flip(img * 0.5, img)
    assert g is None or g > 0.01
