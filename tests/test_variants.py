"""Every option in every variant the README lists: a render of a few pixels each.

Goldman's coat, single scattering, the combed tangent, curved skin, the fur layer (over
curved skin, with multiple scattering), the hybrid and explicit strands, in scalar_rgb,
scalar_spectral, llvm_ad_rgb, llvm_ad_spectral, llvm_ad_mono and the cuda_ad_* variants
(skipped without a GPU). Each image is finite and not negative, and the coat shows (the
furred sphere brighter than the empty sky around it); in the RGB variants it agrees with
llvm_ad_rgb's image of the same option within Monte Carlo error, so that a variant that
renders, but renders something else, fails too.
"""

import os

import numpy as np
import pytest

from conftest import ALL, set_variant_or_skip

RES = 6
SPP = {'scalar': 16, 'other': 64}
OPTIONS = ('goldman', 'single', 'comb', 'curved', 'layer', 'hybrid', 'strands')


def coat(option):
    d = {'type': 'fakefur', 'density': 41700.0, 'length': 0.08, 'radius_base': 1e-4,
         'radius_tip': 5e-5, 'tangent': [1, 1, 3]}
    if option == 'single':
        d['multiple_scattering'] = False
    if option == 'comb':
        d.update(tangent_space='comb', tangent=[1, 0, 0], lift=30.0)
    if option == 'curved':
        d['curved'] = True
    if option == 'layer':
        d.update(shell=True, curved=True)
    if option in ('hybrid', 'strands'):
        d['multiple_scattering'] = False
    if option == 'hybrid':
        d['hybrid'] = True  # split by the loaders (in scalar variants, in the JIT twin)
    return d


def scene(mi, option, distance=4.0):
    return {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 3},
            'sensor': {'type': 'perspective', 'fov': 40,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -distance, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': RES, 'height': RES,
                                'rfilter': {'type': 'box'}}},
            'ball': {'type': 'sphere', 'bsdf': coat(option)},
            'key': {'type': 'directional', 'direction': [1, 1, -1], 'irradiance': 2.0}}


def loaded(mi, option, workdir):
    import fakefur_mi
    from fakefur_mi import hybrid as H, strands
    d = scene(mi, option)
    if option == 'strands':
        with mi.scoped_set_variant(H.jit_variant(mi)):  # growing takes arrays
            grown = strands.grow(mi.load_dict({'type': 'sphere'}), 2000.0, 0.08, 1e-3,
                                 5e-4, seed=0, tangent=(1, 1, 3))
        curve, tangents = os.path.join(workdir, 'c.txt'), os.path.join(workdir, 't.npy')
        strands.write(grown, curve, tangents)
        d['ball_strands'] = strands.strands_shape(d['ball']['bsdf'], curve, tangents)
        return mi.load_dict(d)
    return fakefur_mi.load_dict(d)


def render(variant, option, workdir):
    import mitsuba as mi
    set_variant_or_skip(variant)
    os.makedirs(workdir, exist_ok=True)
    spp = SPP['scalar' if variant.startswith('scalar') else 'other']
    img = np.array(mi.render(loaded(mi, option, workdir), spp=spp, seed=3), np.float64)
    return img, spp


@pytest.mark.parametrize('option', OPTIONS)
@pytest.mark.parametrize('variant', ALL)
def test_every_option_renders_in_every_variant(variant, option, tmp_path):
    img, spp = render(variant, option, str(tmp_path))
    channels = 1 if variant.endswith('_mono') else 3
    assert img.shape == (RES, RES, channels)
    assert np.all(np.isfinite(img)) and img.min() >= 0.0
    lum = img.mean(axis=2)
    centre, corner = lum[2:4, 2:4].mean(), lum[[0, 0, -1, -1], [0, -1, 0, -1]].mean()
    assert centre > 0.01 and centre > 5 * corner, (centre, corner)
    if variant.endswith('_rgb') and variant != 'llvm_ad_rgb':
        ref, ref_spp = render('llvm_ad_rgb', option, str(tmp_path / 'ref'))
        # the means of the coat's pixels: their difference within 5 standard errors of
        # the two renders' noise, measured per pixel from the channels' spread
        a, b = img[2:4, 2:4].mean(), ref[2:4, 2:4].mean()
        noise = max(img[2:4, 2:4].std(), ref[2:4, 2:4].std()) / np.sqrt(4 * min(spp, ref_spp))
        assert abs(a - b) < 5 * noise + 0.02 * b, (a, b, noise)
