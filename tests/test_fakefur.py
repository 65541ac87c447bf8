"""Tests of the fakefur BSDF: the model against a numpy twin, sampling, stability,
parameters, loading and errors."""

import math
import os
import re
import subprocess
import sys
import textwrap

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import fakefur_mi
from fakefur_numpy import DEFAULTS, alpha, beta_integral, eval_fakefur, reference_hair, smoothstep

COLORS = ('hair_color', 'skin_color', 'specular_color')


# -- helpers -------------------------------------------------------------------

def to_dict(prm):
    """A Mitsuba dict for the numpy twin's parameter dict."""
    d = {'type': 'fakefur'}
    for k, v in prm.items():
        if k in COLORS:
            d[k] = {'type': 'rgb', 'value': [float(c) for c in v]}
        elif k == 'tangent':
            d[k] = [float(c) for c in v]
        elif k == 'hair_count':
            d[k] = int(v)
        elif isinstance(v, (str, bool)):
            d[k] = v
        else:
            d[k] = float(v)
    return d


def random_params(rng, max_exponent=200.0):
    prm = dict(DEFAULTS)
    prm.update(kd=rng.uniform(0, 1), ks=rng.uniform(0, 1), exponent=rng.uniform(0, max_exponent),
               kd_skin=rng.uniform(0, 1), density=rng.uniform(0, 5),
               hair_area=rng.uniform(0, 1), hair_count=float(rng.choice([0, 1, 2, 7, 100, 1000])),
               shadow=rng.uniform(0, 1), reflect=rng.uniform(0, 1), transmit=rng.uniform(0, 1),
               surface_attenuation=rng.uniform(0, 1), surface_cos_min=rng.uniform(0, 0.3),
               hair_color=tuple(rng.uniform(0, 1, 3)), skin_color=tuple(rng.uniform(0, 1, 3)),
               specular_color=tuple(rng.uniform(0, 1, 3)), tangent=tuple(rng.normal(size=3)),
               hair_shadow=str(rng.choice(['depth', 'goldman'])))
    prm['surface_cos_max'] = prm['surface_cos_min'] + rng.uniform(0, 0.5)
    if rng.uniform() < 0.5:
        prm['spread'] = rng.uniform(0, 30)
    return prm


def upper_dirs(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1)[:, None]


def interaction(e, uv=None):
    """A zeroed SurfaceInteraction (as chi2's BSDFAdapter builds) with wi = e."""
    n = len(e)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(e.T.astype(np.float32))
    if uv is not None:
        si.uv = mi.Point2f(uv.T.astype(np.float32))
    return si


def jit_eval(bsdf, e, l, ctx=None, uv=None):
    ctx = ctx if ctx is not None else mi.BSDFContext()
    f = bsdf.eval(ctx, interaction(e, uv), mi.Vector3f(l.T.astype(np.float32)))
    f = np.array(f).reshape(-1, dr.width(f))  # (channels, n); width 1 broadcasts
    return np.broadcast_to(f, (f.shape[0], len(e))).T


def scalar_eval(bsdf, e, l, ctx=None):
    ctx = ctx if ctx is not None else mi.BSDFContext()
    out = []
    for ei, li in zip(e, l):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*ei)
        out.append(np.array(bsdf.eval(ctx, si, mi.Vector3f(*li))).ravel())
    return np.array(out)


def assert_close(f, ref, rtol=1e-3):
    """|f - ref| <= rtol |ref| + 1e-6 max|ref| (a floor for float32 near-zeros)."""
    tol = rtol * np.abs(ref) + 1e-6 * max(np.abs(ref).max(), 1e-30)
    err = np.abs(f - ref)
    i = np.unravel_index(np.argmax(err - tol), err.shape)
    assert np.all(err <= tol), f'worst at {i}: got {f[i]}, expected {ref[i]}'


# -- the model -----------------------------------------------------------------

def test_eval_matches_numpy_jit(variants_jit_rgb):
    rng = np.random.default_rng(7)
    for _ in range(40):
        prm = random_params(rng)
        bsdf = mi.load_dict(to_dict(prm))
        e, l = upper_dirs(rng, 2000), upper_dirs(rng, 2000)
        assert_close(jit_eval(bsdf, e, l), eval_fakefur(e, l, prm))


def test_eval_matches_numpy_scalar(variant_scalar_rgb):
    rng = np.random.default_rng(8)
    for _ in range(3):
        prm = random_params(rng)
        bsdf = mi.load_dict(to_dict(prm))
        e, l = upper_dirs(rng, 60), upper_dirs(rng, 60)
        assert_close(scalar_eval(bsdf, e, l), eval_fakefur(e, l, prm))


def test_components(variants_jit_rgb):
    """ctx.component and ctx.type_mask select the diffuse (0) and glossy (1) lobes."""
    rng = np.random.default_rng(9)
    prm = random_params(rng, max_exponent=50)
    bsdf = mi.load_dict(to_dict(prm))
    assert bsdf.component_count() == 2
    e, l = upper_dirs(rng, 1000), upper_dirs(rng, 1000)
    for comp, mask in ((0, (True, False)), (1, (False, True))):
        ctx = mi.BSDFContext()
        ctx.component = comp
        assert_close(jit_eval(bsdf, e, l, ctx), eval_fakefur(e, l, prm, mask))
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.GlossyReflection)
    assert_close(jit_eval(bsdf, e, l, ctx), eval_fakefur(e, l, prm, (False, True)))
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseTransmission)
    assert np.all(jit_eval(bsdf, e, l, ctx) == 0)


def test_one_sided(variant_llvm_ad_rgb):
    rng = np.random.default_rng(10)
    bsdf = mi.load_dict({'type': 'fakefur'})
    e, l = upper_dirs(rng, 100), upper_dirs(rng, 100)
    below = l * np.array([1, 1, -1])
    assert np.all(jit_eval(bsdf, e, below) == 0)
    assert np.all(jit_eval(bsdf, below, l) == 0)
    si = interaction(e)
    assert np.all(np.array(bsdf.pdf(mi.BSDFContext(), si, mi.Vector3f(below.T))) == 0)


def test_defaults(variant_llvm_ad_rgb):
    """The sRGB defaults are colour-science's decoding of figure 4's colours."""
    import colour
    params = mi.traverse(mi.load_dict({'type': 'fakefur'}))
    for name, srgb in (('hair_color', (209, 146, 117)), ('skin_color', (255, 182, 193))):
        expected = colour.cctf_decoding(np.array(srgb) / 255, function='sRGB')
        assert np.allclose(np.array(params[f'{name}.value']).ravel(), expected, atol=1e-6)
    assert np.allclose(np.array(params['tangent']).ravel(), [1, 1, 3])
    assert params['hair_count'][0] == 100


def test_hair_geometry_alternative(variant_llvm_ad_rgb):
    """length / radius_base / radius_tip give A_h = l (r_b + r_t)."""
    rng = np.random.default_rng(11)
    e, l = upper_dirs(rng, 500), upper_dirs(rng, 500)
    geo = mi.load_dict({'type': 'fakefur', 'length': 2.0, 'radius_base': 0.05,
                        'radius_tip': 0.01, 'density': 3.0})
    prm = dict(DEFAULTS, hair_area=2.0 * 0.06, density=3.0, length=2.0, radius_base=0.05,
               radius_tip=0.01)
    assert_close(jit_eval(geo, e, l), eval_fakefur(e, l, prm))


def test_eval_matches_numpy_with_the_hairs_width(variant_llvm_ad_rgb):
    """Coats with the hair's length and radii, whose view and light paths run through the
    same hairs where they lie on the same side of the hair (docs/MODEL.md): against the
    twin's midpoint rule over the first hair's depth, the kernel's 4-point rule within
    0.5 %; half the directions in the plane of the hair and the view, where it counts."""
    rng = np.random.default_rng(21)
    for _ in range(12):
        length = rng.uniform(0.01, 0.2)
        rb, rt = rng.uniform(1e-4, 3e-3), rng.uniform(1e-5, 3e-3)
        d_ah = rng.choice([0.3, 2.0, 8.0])
        prm = dict(DEFAULTS, length=length, radius_base=rb, radius_tip=rt,
                   hair_area=length * (rb + rt), density=d_ah / (length * (rb + rt)),
                   hair_count=float(rng.choice([0, 100])), shadow=rng.uniform(0.2, 0.8),
                   tangent=tuple(rng.normal(size=3) * [1, 1, 0.5] + [0, 0, 0.8]),
                   multiple_scattering=bool(rng.integers(2)))
        t = np.asarray(prm['tangent']) / np.linalg.norm(prm['tangent'])
        e = upper_dirs(rng, 200)
        l = upper_dirs(rng, 200)
        # the light in the plane of the hair and the view, on the view's side
        w = e[:100] + rng.uniform(-0.8, 0.8, (100, 1)) * t
        w[:, 2] = np.abs(w[:, 2]) + 0.05
        l[:100] = w / np.linalg.norm(w, axis=1)[:, None]
        d = {k: v for k, v in to_dict(prm).items() if k != 'hair_area'}
        bsdf = mi.load_dict(d)
        assert_close(jit_eval(bsdf, e, l), eval_fakefur(e, l, prm), rtol=5e-3)


def test_alpha_limits():
    """The numpy twin's alpha: n -> infinity limit, grazing limit, small-x slope."""
    t = np.array([0.0, 0.0, 1.0])
    v = np.array([[math.sin(1.0), 0.0, math.cos(1.0)]])
    prm = dict(DEFAULTS, density=2.0, hair_area=0.3, hair_count=1e7)
    x = 2.0 * 0.3 * math.tan(1.0)
    assert abs(alpha(v, t, prm)[0] - (1 - math.exp(-x))) < 1e-6
    assert abs(alpha(v, t, dict(prm, hair_count=0))[0] - (1 - math.exp(-x))) < 1e-12
    assert abs(alpha(v, t, dict(prm, hair_count=1))[0] - min(x, 1.0)) < 1e-12


def test_beta_integral():
    """B(p) of the twin against a trapezoid integral of cos^p."""
    th = np.linspace(-math.pi / 2, math.pi / 2, 200001)
    for p in (0.0, 1.0, 2.5, 20.0, 300.0):
        assert abs(np.trapezoid(np.cos(th) ** p, th) / beta_integral(p) - 1) < 1e-6


def test_cos_power_integral_float32(variant_llvm_ad_rgb):
    """The plugin's B(p) (lgamma, then the asymptotic series) to 1e-5 in float32."""
    from fakefur_mi.model import core
    ps = np.concatenate([np.linspace(0, 40, 401), np.geomspace(40, 1e5, 200)])
    got = np.array(core.cos_power_integral(mi.Float(ps.astype(np.float32))))
    ref = np.array([beta_integral(float(np.float32(p))) for p in ps])
    assert np.max(np.abs(got / ref - 1)) < 1e-5


# -- energy --------------------------------------------------------------------

def hemisphere_grid(n_mu=512, n_phi=1024):
    mu = (np.arange(n_mu) + 0.5) / n_mu
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    mu, phi = np.meshgrid(mu, phi, indexing='ij')
    s = np.sqrt(1 - mu ** 2)
    dirs = np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=-1).reshape(-1, 3)
    return dirs, 2 * math.pi / (n_mu * n_phi)


def albedo(bsdf, e, dirs, d_omega):
    """Midpoint-rule integral of eval(E, L) over the hemisphere of L."""
    n = len(dirs)
    si = interaction(np.repeat(e[None, :], n, axis=0))
    f = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(dirs.T.astype(np.float32))))
    return f.reshape(f.shape[0], -1).sum(axis=1) * d_omega


FURNACE_WI = [(0.0, 0.0, 1.0), (0.5, 0.1, 0.86), (0.9, -0.3, 0.3), (-0.99, 0.0, 0.14),
              (0.0, 0.999, 0.0447)]


@pytest.mark.parametrize('config', [
    dict(kd=0.5, ks=0.5),
    dict(kd=0.2, ks=0.8, exponent=100.0, density=30.0, hair_area=0.5, shadow=0.0),
    dict(kd=1.0, ks=0.0, density=1e3, shadow=0.0, tangent=[1, 0, 0]),
    dict(kd=0.0, ks=1.0, exponent=0.0, density=50.0, shadow=0.0, tangent=[0, 0, 1]),
    dict(kd=0.3, ks=0.7, exponent=5.0, density=10.0, shadow=0.0, hair_count=0,
         tangent=[0.3, -1, 0.2]),
    dict(kd=0.2, ks=0.8, exponent=100.0, density=3.0, shadow=0.0, spread=30.0),
])
def test_white_furnace(variant_llvm_ad_rgb, config):
    """Goldman's model (multiple_scattering false): kd + ks <= 1, colours and rho <= 1:
    albedo <= 1 for every wi (MODEL.md's normalisation)."""
    d = {'type': 'fakefur', 'surface_attenuation': 0.0, 'kd_skin': 1.0,
         'hair_color': 1.0, 'skin_color': 1.0, 'specular_color': 1.0,
         'multiple_scattering': False}
    d.update(config)
    bsdf = mi.load_dict(d)
    dirs, d_omega = hemisphere_grid()
    for wi in FURNACE_WI:
        e = np.array(wi) / np.linalg.norm(wi)
        a = albedo(bsdf, e, dirs, d_omega)
        assert np.all(a <= 1.0 + 2e-3), (wi, a)
        assert np.all(a > 0.0)


def test_furnace_no_fur(variant_llvm_ad_rgb):
    """Density 0: the albedo is exactly kd_skin * skin_color (a Lambertian skin)."""
    bsdf = mi.load_dict({'type': 'fakefur', 'density': 0.0, 'kd_skin': 0.8,
                         'skin_color': {'type': 'rgb', 'value': [0.9, 0.5, 0.2]}})
    dirs, d_omega = hemisphere_grid()
    for wi in FURNACE_WI:
        e = np.array(wi) / np.linalg.norm(wi)
        assert np.allclose(albedo(bsdf, e, dirs, d_omega), 0.8 * np.array([0.9, 0.5, 0.2]),
                           rtol=1e-3)


def rotated_interaction(e_world, angle):
    """A SurfaceInteraction on the skin z = 0 whose shading frame is turned about the
    normal by ``angle``, seeing the world directions ``e_world`` (N, 3)."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(e_world))
    c, s = math.cos(angle), math.sin(angle)
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(c, s, 0), mi.Vector3f(-s, c, 0), mi.Vector3f(0, 0, 1))
    si.wi = si.to_local(mi.Vector3f(e_world.T.astype(np.float32)))
    return si


@pytest.mark.parametrize('config', [
    {},
    {'exponent': 100.0, 'ks': 0.8, 'kd': 0.2, 'density': 30.0, 'shadow': 0.2},
    {'tangent': [0.9, -0.2, 0.1], 'density': 5.0, 'hair_count': 0},
    {'tangent': [0.5, 0.2, 0.8], 'density': 8.0, 'spread': 20.0},
])
def test_shading_frame_invariance(variants_jit_rgb, config):
    """With the hair given in world space, the coat is a function of the world
    directions and the normal: turning the shading frame about the normal (Mitsuba's
    own BSDFs are tested the same way) leaves eval and pdf as they were, within float32
    rounding (the multiple-scattering rule sits against the hair, MODEL.md)."""
    d = {'type': 'fakefur', 'tangent_space': 'world', 'tangent': [0.3, 0.5, 0.8]}
    d.update(config)
    bsdf = mi.load_dict(d)
    rng = np.random.default_rng(7)
    e, l = upper_dirs(rng, 256), upper_dirs(rng, 256)
    ctx = mi.BSDFContext()
    out = []
    for angle in (0.0, 0.7, 2.1, 4.0):
        si = rotated_interaction(e, angle)
        wo = si.to_local(mi.Vector3f(l.T.astype(np.float32)))
        f = np.array(bsdf.eval(ctx, si, wo))
        out.append((f.reshape(-1, len(e)), np.array(bsdf.pdf(ctx, si, wo))))
    for f, pdf in out[1:]:
        assert_close(f, out[0][0], rtol=1e-4)
        assert_close(pdf, out[0][1], rtol=1e-4)


# -- sampling ------------------------------------------------------------------

CHI2_CASES = [
    ('default', {}, (0.0, 0.0, 1.0)),
    ('default_oblique', {}, (0.6, 0.2, 0.3)),
    ('narrow', {'exponent': 100.0}, (0.3, -0.4, 0.8)),
    ('narrow_grazing', {'exponent': 100.0}, (0.9999, 0.0, 0.01)),
    ('grazing', {}, (-0.2, 0.999, 0.005)),
    ('flat_lobe', {'exponent': 0.0, 'ks': 0.9, 'kd': 0.1}, (0.5, 0.5, 0.7)),
    ('p1_dense', {'exponent': 1.0, 'tangent': [1, 0, 0.1], 'density': 10.0}, (0.2, 0.1, 0.9)),
    ('glossy_only', {'kd': 0.0, 'kd_skin': 0.0, 'ks': 1.0, 'density': 100.0,
                     'exponent': 30.0}, (0.4, 0.0, 0.9)),
    ('world_zero_frame', {'tangent_space': 'world', 'exponent': 40.0}, (0.5, 0.0, 0.86)),
    ('n_infinite', {'hair_count': 0, 'density': 5.0, 'tangent': [-1, 2, 0.5]},
     (0.1, 0.7, 0.7)),
    # the cone's azimuth is drawn over its arc above the skin: hair lying in the skin
    # (half the cone below it), standing along N (the arc is all or nothing), and a
    # cone that just clips the horizon
    ('hair_in_skin', {'tangent': [1, 0.3, 0.0], 'exponent': 30.0, 'ks': 0.8},
     (0.4, 0.1, 0.9)),
    ('hair_along_n', {'tangent': [0, 0, 1], 'exponent': 25.0, 'ks': 0.8}, (0.5, 0.2, 0.84)),
    ('cone_clips_horizon', {'tangent': [1, 0, 1.2], 'exponent': 60.0, 'ks': 0.9},
     (-0.8, 0.1, 0.3)),
    # the hairs' spread: the cone sampled at the widest exponent of its lobe
    ('spread', {'spread': 20.0, 'exponent': 80.0, 'ks': 0.8}, (0.3, -0.4, 0.8)),
]


@pytest.mark.parametrize('name,config,wi', CHI2_CASES, ids=[c[0] for c in CHI2_CASES])
def test_chi2(variants_jit_rgb, name, config, wi):
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
    d = {'type': 'fakefur'}
    d.update(config)
    wi = np.array(wi) / np.linalg.norm(wi)
    sample_func, pdf_func = BSDFAdapter('fakefur', d, wi=mi.ScalarVector3f(*wi))
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func,
                         pdf_func=pdf_func, sample_dim=3, ires=16)
    assert chi2.run(), chi2.messages


@pytest.mark.parametrize('component', [0, 1])
def test_chi2_single_component(variant_llvm_ad_rgb, component):
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
    ctx = mi.BSDFContext()
    ctx.component = component
    wi = np.array([0.4, 0.3, 0.8]) / np.linalg.norm([0.4, 0.3, 0.8])
    sample_func, pdf_func = BSDFAdapter('fakefur', {'type': 'fakefur', 'exponent': 50.0},
                                        wi=mi.ScalarVector3f(*wi), ctx=ctx)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func,
                         pdf_func=pdf_func, sample_dim=3, ires=16)
    assert chi2.run(), chi2.messages


def sample_batch(bsdf, e, n, seed, ctx=None):
    ctx = ctx if ctx is not None else mi.BSDFContext()
    rng = np.random.default_rng(seed)
    si = interaction(np.repeat(e[None, :], n, axis=0))
    s1 = mi.Float(rng.uniform(size=n).astype(np.float32))
    s2 = mi.Point2f(rng.uniform(size=(2, n)).astype(np.float32))
    bs, w = bsdf.sample(ctx, si, s1, s2)
    return si, bs, w


@pytest.mark.parametrize('tangent', [[1, 0.3, 0.0], [1, 0, 0.5], [0.2, -1, 0.05]])
def test_no_highlight_sample_is_spent_below_the_skin(variant_llvm_ad_rgb, tangent):
    """Highlight samples land above the skin: for hair lying in the skin half its mirror
    cone is below it, and a uniform azimuth would waste half the samples. The only
    samples lost are offsets beta that carry the cone past T's poles
    (theta_L = pi - theta_E - beta outside [0, pi]) or wholly below the skin (its
    highest point, at cos(theta_L - gamma), gamma the angle of T from N, below it),
    whose probability under cos^p is integrated here."""
    p = 30.0
    bsdf = mi.load_dict({'type': 'fakefur', 'tangent': tangent, 'exponent': p})
    ctx = mi.BSDFContext()
    ctx.component = 1  # the highlight alone
    e = np.array([0.3, 0.2, 0.93])
    e /= np.linalg.norm(e)
    n = 40000
    _, bs, w = sample_batch(bsdf, e, n, 3, ctx)
    pdf, wz = np.array(bs.pdf), np.array(bs.wo.z)
    assert not np.any((pdf > 0) & (wz <= 0))
    t = np.asarray(tangent, float) / np.linalg.norm(tangent)
    theta_e = math.acos(np.clip(t @ e, -1, 1))
    beta = np.linspace(-math.pi / 2, math.pi / 2, 200001)
    dens = np.cos(beta) ** p
    theta_l = math.pi - theta_e - beta
    gamma = math.acos(np.clip(t[2], -1, 1))
    lost = (theta_l < 0) | (theta_l > math.pi) | (np.cos(theta_l - gamma) <= 0)
    expected = dens[lost].sum() / dens.sum()
    wasted = np.mean(pdf == 0)
    assert abs(wasted - expected) <= 4 * math.sqrt(max(expected, 1e-4) / n) + 1e-4, (
        wasted, expected)
    assert np.all(np.isfinite(np.array(w)))


def test_sample_weight_and_pdf(variants_jit_rgb):
    """sample()'s pdf is pdf(wo), its weight eval(wo) / pdf(wo); eval_pdf = (eval, pdf).
    The highlight is sampled where it has light to give: not for K_s = 0, nor where its
    mirror cone lies below the skin (the default tangent (1, 1, 3) seen from this E:
    the cone about -T, 29 degrees wide, is below the horizon)."""
    ctx = mi.BSDFContext()
    for config, highlight in (({}, False), ({'exponent': 100.0, 'density': 20.0}, False),
                              ({'tangent': [1, 0.2, 0.3]}, True),
                              ({'tangent': [1, 0.2, 0.3], 'exponent': 100.0,
                                'density': 20.0}, True),
                              ({'ks': 0.0, 'tangent': [1, 0.2, 0.3]}, False)):
        bsdf = mi.load_dict(dict({'type': 'fakefur'}, **config))
        e = np.array([0.5, -0.2, 0.84]) / np.linalg.norm([0.5, -0.2, 0.84])
        si, bs, w = sample_batch(bsdf, e, 10000, 1)
        f = np.array(bsdf.eval(ctx, si, bs.wo))
        pdf = np.array(bsdf.pdf(ctx, si, bs.wo))
        f2, pdf2 = bsdf.eval_pdf(ctx, si, bs.wo)
        w, bpdf = np.array(w), np.array(bs.pdf)
        ok = bpdf > 0
        glossy = np.array(bs.sampled_component) == 1
        assert np.all(ok[~glossy])  # cosine samples are always valid
        assert ok.mean() > 0.3  # cone samples may leave the hemisphere
        assert np.allclose(bpdf[ok], pdf[ok], rtol=1e-5)
        assert np.allclose(w[:, ok], f[:, ok] / pdf[ok], rtol=1e-4, atol=1e-7)
        assert np.all(w[:, ~ok] == 0)
        assert np.array_equal(np.array(f2), f) and np.array_equal(np.array(pdf2), pdf)
        flags = np.array(bs.sampled_type)
        assert np.all(flags[glossy] == +mi.BSDFFlags.GlossyReflection)
        assert np.all(flags[~glossy] == +mi.BSDFFlags.DiffuseReflection)
        assert (glossy.mean() > 0.01) == highlight, (config, glossy.mean())


def test_sampling_estimates_albedo(variant_llvm_ad_rgb):
    """The mean sample weight estimates the albedo that quadrature gives."""
    bsdf = mi.load_dict({'type': 'fakefur', 'exponent': 60.0, 'density': 8.0})
    dirs, d_omega = hemisphere_grid()
    e = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
    ref = albedo(bsdf, e, dirs, d_omega)
    _, _, w = sample_batch(bsdf, e, 400000, 2)
    w = np.array(w)
    est, err = w.mean(axis=1), w.std(axis=1) / math.sqrt(w.shape[1])
    assert np.all(np.abs(est - ref) < 5 * err + 1e-4), (est, ref, err)


# -- stability on hard cases -----------------------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

HARD_PARAMS = st.fixed_dictionaries({
    'density': st.sampled_from([0.0, 1e-6, 1.0, 1e3, 1e6]) | st.floats(0, 1e6),
    'hair_area': st.sampled_from([0.0, 0.15, 1.0, 10.0]),
    'hair_count': st.sampled_from([0, 1, 2, 100, 10 ** 6]),
    'exponent': st.sampled_from([0.0, 1e-3, 1.0, 20.0, 1e3, 1e4]) | st.floats(0, 1e4),
    'shadow': st.floats(0, 1),
    'kd': st.floats(0, 1), 'ks': st.floats(0, 1),
    'tangent': st.sampled_from([(0, 0, 0), (0, 0, 1), (0, 0, -1), (1, 0, 0), (1, 1, 3),
                                (1e-9, 0, 1), (1, 0, 1e-9), (0, 1e-30, 0)])
    | st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
})


def hard_directions(t):
    """Grazing directions, directions along T, N and the mirror of T, and near them."""
    t = np.asarray(t, dtype=np.float64)
    nt = np.linalg.norm(t)
    t = t / nt if nt > 1e-7 else np.array([0.0, 0.0, 1.0])
    dirs = [(0, 0, 1), (1, 0, 1e-7), (0, 1, 1e-7), (1, 0, 0), (-0.7071, 0.7071, 0),
            (1, 1e-7, 1e-7), tuple(t), tuple(-t), (t[0], t[1], abs(t[2])),
            (t[0] + 1e-4, t[1], abs(t[2]) + 1e-7), (-t[0], -t[1], abs(t[2]) + 1e-7),
            (1e-4, 0, 1), (0.3, 0.4, 0.866)]
    d = np.array(dirs, dtype=np.float64)
    n = np.linalg.norm(d, axis=1)
    return d / np.where(n > 0, n, 1)[:, None]


class HardCase:
    """One loaded BSDF whose parameters each example sets through mi.traverse."""
    bsdf = params = None


@pytest.fixture(scope='module', autouse=True)
def _drop_the_hard_case():
    """HardCase's BSDF goes with this module: a live plugin stays in Dr.Jit's registry,
    which traces it into every later call on BSDFs (and keeps a later test's render
    from being frozen)."""
    yield
    HardCase.bsdf = HardCase.params = None


@given(prm=HARD_PARAMS)
@settings(max_examples=150, deadline=None)
def test_hard_cases_finite(prm):
    set_or_skip = __import__('conftest').set_variant_or_skip
    set_or_skip('llvm_ad_rgb')
    if HardCase.bsdf is None or HardCase.bsdf.variant_name() != mi.variant():
        HardCase.bsdf = mi.load_dict({'type': 'fakefur'})
        HardCase.params = mi.traverse(HardCase.bsdf)
    params = HardCase.params
    for k in ('density', 'hair_area', 'exponent', 'shadow', 'kd', 'ks'):
        params[f'{k}.value'] = prm[k]
    params['hair_count'] = float(prm['hair_count'])
    params['tangent'] = mi.Vector3f(prm['tangent'])
    params.update()
    bsdf = HardCase.bsdf
    d = hard_directions(prm['tangent'])
    e = np.repeat(d, len(d), axis=0)
    l = np.tile(d, (len(d), 1))
    ctx = mi.BSDFContext()
    si = interaction(e)
    f, pdf = bsdf.eval_pdf(ctx, si, mi.Vector3f(l.T.astype(np.float32)))
    f, pdf = np.array(f), np.array(pdf)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    assert np.all(np.isfinite(pdf)) and np.all(pdf >= 0)
    rng = np.random.default_rng(0)
    s1 = mi.Float(rng.uniform(size=len(e)).astype(np.float32))
    s2 = mi.Point2f(rng.uniform(size=(2, len(e))).astype(np.float32))
    bs, w = bsdf.sample(ctx, si, s1, s2)
    w, bpdf = np.array(w), np.array(bs.pdf)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    assert np.all(np.isfinite(bpdf)) and np.all(bpdf >= 0)
    wo = np.array(bs.wo)
    assert np.all(np.isfinite(wo))


def test_grazing_view_and_light_together_stay_finite(variant_llvm_ad_rgb):
    """E and L both grazing and close together over a coat with the hair's width (the
    close-up scene's: hairs as wide as they are long): the skin's shadow (1 - alpha(L))
    e^ov has 1 - alpha(L) underflow while e^ov overflows in float32; it is taken in the
    log (it rendered NaN in 1 sample of 10^5 there)."""
    rng = np.random.default_rng(41)
    n = 200000
    for t in ([0.3, 0.1, -0.95], [0.77, -0.62, -0.19], [0.27, -0.19, 0.94]):
        for ms in (True, False):
            bsdf = mi.load_dict({'type': 'fakefur', 'density': 20.0, 'length': 0.3,
                                 'radius_base': 0.333333333, 'radius_tip': 0.166666667,
                                 'tangent': t, 'multiple_scattering': ms})
            e = upper_dirs(rng, n)
            e[:, 2] = rng.uniform(1e-4, 0.03, n)
            e /= np.linalg.norm(e, axis=1)[:, None]
            l = e + rng.normal(scale=0.05, size=(n, 3))
            l[:, 2] = np.abs(l[:, 2])
            l /= np.linalg.norm(l, axis=1)[:, None]
            f = jit_eval(bsdf, e, l)
            assert np.all(np.isfinite(f)), (t, ms, int((~np.isfinite(f)).sum()))


def test_float32_near_parallel(variant_llvm_ad_rgb):
    """|cos| ~ 1: sines from cross products keep eval accurate next to T."""
    t = np.array([0.2, -0.3, 0.93])
    t /= np.linalg.norm(t)
    prm = dict(DEFAULTS, tangent=tuple(t), density=4.0, exponent=10.0)
    bsdf = mi.load_dict(to_dict(prm))
    rng = np.random.default_rng(3)
    off = rng.normal(size=(2000, 3)) * np.geomspace(1e-3, 1e-1, 2000)[:, None]
    l = t + off
    l /= np.linalg.norm(l, axis=1)[:, None]
    e = upper_dirs(rng, 2000)
    l32 = l.astype(np.float32).astype(np.float64)  # the directions float32 sees
    l32 /= np.linalg.norm(l32, axis=1)[:, None]
    assert_close(jit_eval(bsdf, e, l32), eval_fakefur(e, l32, prm), rtol=2e-3)


# -- textures ------------------------------------------------------------------

def test_checkerboard_density(variant_llvm_ad_rgb):
    """A checkerboard texture drives density point by point."""
    bsdf = mi.load_dict({'type': 'fakefur', 'density': {
        'type': 'checkerboard', 'color0': 0.5, 'color1': 4.0}})
    rng = np.random.default_rng(4)
    e, l = upper_dirs(rng, 400), upper_dirs(rng, 400)
    uv = rng.uniform(0.02, 0.98, size=(400, 2))
    # Mitsuba's checkerboard: color1 where (u < .5) == (v < .5), else color0
    dens = np.where((uv[:, 0] < 0.5) == (uv[:, 1] < 0.5), 4.0, 0.5)
    got = jit_eval(bsdf, e, l, uv=uv)
    for dval in (0.5, 4.0):
        m = dens == dval
        assert_close(got[m], eval_fakefur(e[m], l[m], dict(DEFAULTS, density=dval)))


def test_bitmap_hair_color(variant_llvm_ad_rgb, tmp_path):
    """A bitmap hair colour is evaluated at the point's uv."""
    img = np.zeros((2, 2, 3), dtype=np.float32)
    img[0, 0], img[0, 1], img[1, 0], img[1, 1] = [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]
    path = str(tmp_path / 'hair.exr')
    mi.Bitmap(img).write(path)
    bsdf = mi.load_dict({'type': 'fakefur', 'density': 10.0, 'hair_color': {
        'type': 'bitmap', 'filename': path, 'filter_type': 'nearest', 'raw': True}})
    rng = np.random.default_rng(5)
    e, l = upper_dirs(rng, 200), upper_dirs(rng, 200)
    uv = rng.uniform(0.05, 0.95, size=(200, 2))
    got = jit_eval(bsdf, e, l, uv=uv)
    px = img[(uv[:, 1] * 2).astype(int), (uv[:, 0] * 2).astype(int)]
    for c in np.unique(px, axis=0):
        m = np.all(px == c, axis=1)
        assert_close(got[m], eval_fakefur(e[m], l[m], dict(DEFAULTS, density=10.0,
                                                          hair_color=tuple(c))))


PLY = """ply
format ascii 1.0
element vertex 4
property float x
property float y
property float z
property float hair_x
property float hair_y
property float hair_z
element face 2
property list uchar int vertex_indices
end_header
-1 -1 0 1 0 0.5
1 -1 0 1 0 0.5
1 1 0 0 1 0.5
-1 1 0 0 1 0.5
3 0 1 2
3 0 2 3
"""


def test_mesh_attribute_tangent(variants_all, tmp_path):
    """A per-vertex hair direction (mesh_attribute, world space), in every variant:
    the same as a constant local tangent equal to the interpolated direction."""
    path = tmp_path / 'quad.ply'
    path.write_text(PLY)
    fur = {'type': 'fakefur', 'density': 20.0, 'tangent_space': 'world',
           'tangent': {'type': 'mesh_attribute', 'name': 'vertex_hair'}}
    scene = mi.load_dict({'type': 'scene', 'quad': {'type': 'ply', 'filename': str(path),
                                                    'bsdf': fur}})
    e = mi.ScalarVector3f(0.3, -0.2, 0.93) / 0.9962
    l = mi.ScalarVector3f(-0.5, 0.4, 0.77) / 1.0
    ctx = mi.BSDFContext()
    for x, y in ((0.9, -0.8), (-0.8, 0.9), (0.1, 0.2)):
        si = scene.ray_intersect(mi.Ray3f(mi.Point3f(x, y, 1.0), mi.Vector3f(0, 0, -1)))
        hair = si.shape.eval_attribute_3('vertex_hair', si)
        si.wi = si.to_local(dr.normalize(mi.Vector3f(e)))
        wo = si.to_local(dr.normalize(mi.Vector3f(l)))
        f = np.array(si.bsdf().eval(ctx, si, wo)).ravel()
        t_local = np.array(si.to_local(mi.Vector3f(hair))).ravel()
        const = mi.load_dict({'type': 'fakefur', 'density': 20.0,
                              'tangent': [float(c) for c in t_local]})
        g = np.array(const.eval(ctx, si, wo)).ravel()
        assert np.allclose(f, g, rtol=1e-5) and np.all(f > 0), (f, g)
        if mi.is_rgb:
            e_l = np.array(si.wi).ravel()
            prm = dict(DEFAULTS, density=20.0, tangent=tuple(t_local))
            ref = eval_fakefur(e_l[None] / np.linalg.norm(e_l),
                               np.array(wo).reshape(1, 3) / np.linalg.norm(np.array(wo)), prm)
            assert np.allclose(f, ref[0], rtol=2e-3), (f, ref)


def test_spectral_tangent_is_raw(tmp_path):
    """In spectral and mono variants an <rgb> tangent is three raw components."""
    from conftest import set_variant_or_skip
    for variant in ('llvm_ad_spectral', 'llvm_ad_mono', 'scalar_spectral'):
        set_variant_or_skip(variant)
        xml = ('<bsdf version="3.0.0" type="fakefur"><{0} name="tangent" value="1, -2, 0.5"/>'
               '</bsdf>')
        a = mi.traverse(mi.load_string(xml.format('rgb')))['tangent']
        b = mi.traverse(mi.load_string(xml.format('vector')))['tangent']
        assert np.allclose(np.array(a).ravel(), [1, -2, 0.5])
        assert np.allclose(np.array(b).ravel(), [1, -2, 0.5])


# -- loading, variants ----------------------------------------------------------

def test_xml_and_dict_agree(variants_all_rgb):
    xml = """<bsdf version="3.0.0" type="fakefur">
        <rgb name="hair_color" value="0.7, 0.4, 0.2"/>
        <float name="density" value="2.5"/>
        <float name="exponent" value="35"/>
        <integer name="hair_count" value="20"/>
        <vector name="tangent" value="0, 1, 1"/>
        <string name="tangent_space" value="local"/>
    </bsdf>"""
    a = mi.load_string(xml)
    b = mi.load_dict({'type': 'fakefur', 'hair_color': {'type': 'rgb', 'value': [0.7, 0.4, 0.2]},
                      'density': 2.5, 'exponent': 35.0, 'hair_count': 20,
                      'tangent': [0, 1, 1], 'tangent_space': 'local'})
    rng = np.random.default_rng(6)
    e, l = upper_dirs(rng, 20), upper_dirs(rng, 20)
    ev = scalar_eval if mi.variant().startswith('scalar') else jit_eval
    fa, fb = ev(a, e, l), ev(b, e, l)
    assert np.array_equal(fa, fb)
    prm = dict(DEFAULTS, hair_color=(0.7, 0.4, 0.2), density=2.5, exponent=35.0,
               hair_count=20.0, tangent=(0, 1, 1))
    assert_close(fa, eval_fakefur(e, l, prm))


def run_python(code):
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    return subprocess.run([sys.executable, '-c', textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=300)


def test_a_coat_alone_in_its_process_is_called_as_one_of_two_bsdfs():
    """Where a process has a single BSDF, Dr.Jit compiles the call on BSDFs as a direct
    call (inlined into the integrator's loop, run for every packet: a fakefur sphere
    alone in its process took 1.8x the render time, benchmarks/overhead.py); the coat
    keeps a second BSDF alive, so that a scene whose only BSDF it is gets Dr.Jit's loop
    over the instances that a packet's lanes hold. Read from Dr.Jit's own log of a
    fresh process (in this one, other tests' BSDFs may be alive), which it prints on stdout."""
    if fakefur_mi.llvm_problem():
        pytest.skip(fakefur_mi.llvm_problem())
    r = run_python("""
        import drjit as dr
        import mitsuba as mi
        mi.set_variant('llvm_ad_rgb')
        import fakefur_mi
        scene = mi.load_dict({'type': 'scene', 'integrator': {'type': 'path'},
                              'sensor': {'type': 'perspective', 'film': {
                                  'type': 'hdrfilm', 'width': 8, 'height': 8}},
                              'ball': {'type': 'sphere', 'center': [0, 0, 4],
                                       'bsdf': {'type': 'fakefur'}},
                              'sky': {'type': 'constant'}})
        dr.set_log_level(dr.LogLevel.InfoSym)
        dr.eval(mi.render(scene, spp=1))
    """)
    assert r.returncode == 0, r.stderr
    calls = re.findall(r'call \("BSDF::[a-z_]+\(\)"\) with (\d+) instance', r.stdout)
    assert calls and all(int(n) == 2 for n in calls), calls


def test_import_before_variant_then_switch():
    """Import with no variant set sets none; fakefur then loads in each variant set."""
    r = run_python("""
        import mitsuba as mi
        import fakefur_mi
        assert mi.variant() is None, mi.variant()
        for v in ['scalar_rgb', 'llvm_ad_rgb', 'scalar_spectral', 'llvm_ad_mono', 'llvm_ad_rgb']:
            mi.set_variant(v)
            b = mi.load_dict({'type': 'fakefur'})
            assert b.variant_name() == v, (b.variant_name(), v)
        print('ok')
    """)
    assert r.returncode == 0 and 'ok' in r.stdout, r.stderr


def test_import_after_variant():
    r = run_python("""
        import mitsuba as mi
        mi.set_variant('llvm_ad_rgb')
        import fakefur_mi
        mi.load_dict({'type': 'fakefur'})
        mi.set_variant('scalar_rgb')
        mi.load_dict({'type': 'fakefur'})
        fakefur_mi.register()  # idempotent
        mi.load_dict({'type': 'fakefur'})
        print('ok')
    """)
    assert r.returncode == 0 and 'ok' in r.stdout, r.stderr


def tiny_scene(bsdf):
    return {
        'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 4},
        'sensor': {'type': 'perspective', 'fov': 35,
                   'to_world': mi.ScalarTransform4f().look_at(origin=[0, 0, 4],
                                                              target=[0, 0, 0], up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': 16, 'height': 16},
                   'sampler': {'type': 'independent', 'sample_count': 4}},
        'ball': {'type': 'sphere', 'bsdf': bsdf},
        'sun': {'type': 'directional', 'direction': [-1, -1, -1], 'irradiance': 3.0},
        'sky': {'type': 'constant', 'radiance': 0.3},
    }


def test_tiny_render(variants_all):
    img = np.array(mi.render(mi.load_dict(tiny_scene({'type': 'fakefur', 'density': 3.0}))))
    assert np.all(np.isfinite(img))
    assert 0.05 < img[..., :3].mean() < 2.0


def test_polarized_is_refused():
    from conftest import set_variant_or_skip
    set_variant_or_skip('llvm_ad_spectral_polarized')
    with pytest.raises(Exception, match='polarized variants are not supported'):
        mi.load_dict({'type': 'fakefur'})


# -- differentiable parameters ------------------------------------------------------

def test_update_without_recompile(variant_llvm_ad_rgb):
    """A traversed parameter changes the render with no reload and no new kernel."""
    scene = mi.load_dict(tiny_scene({'type': 'fakefur', 'density': 3.0}))
    params = mi.traverse(scene)
    key = 'ball.bsdf.kd.value'
    assert key in params
    params[key] = 0.3
    params['ball.bsdf.hair_count'] = 50.0
    params.update()
    dr.eval(mi.render(scene, seed=1))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()  # clear
    images = []
    for kd, n in ((0.9, 10.0), (0.1, 0.0)):
        params[key] = kd
        params['ball.bsdf.hair_count'] = n
        params.update()
        img = mi.render(scene, seed=1)
        dr.eval(img)
        images.append(np.array(img))
    history = dr.kernel_history()
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    compiled = [h for h in history if h['type'] == dr.KernelType.JIT and not h['cache_hit']]
    assert not compiled, f'{len(compiled)} kernels compiled after a parameter update'
    assert images[0].mean() > images[1].mean()


def test_gradients(variant_llvm_ad_rgb):
    """dr.backward through a render gives finite, non-zero gradients."""
    scene = mi.load_dict(tiny_scene({'type': 'fakefur', 'density': 3.0}))
    params = mi.traverse(scene)
    keys = ['ball.bsdf.hair_color.value', 'ball.bsdf.skin_color.value',
            'ball.bsdf.density.value', 'ball.bsdf.exponent.value', 'ball.bsdf.kd.value',
            'ball.bsdf.tangent']
    for k in keys:
        dr.enable_grad(params[k])
    params.update()
    img = mi.render(scene, params, seed=3, spp=8)
    dr.backward(dr.mean(img, axis=None))
    for k in keys:
        g = np.array(dr.grad(params[k])).ravel()
        assert np.all(np.isfinite(g)), k
        assert np.any(g != 0), k


def test_gradient_matches_finite_difference(variant_llvm_ad_rgb):
    """d eval / d density by AD equals a central difference of the numpy twin."""
    bsdf = mi.load_dict({'type': 'fakefur', 'density': 2.0, 'exponent': 30.0})
    params = mi.traverse(bsdf)
    dr.enable_grad(params['density.value'])
    params.update()
    rng = np.random.default_rng(12)
    e, l = upper_dirs(rng, 64), upper_dirs(rng, 64)
    f = bsdf.eval(mi.BSDFContext(), interaction(e), mi.Vector3f(l.T.astype(np.float32)))
    dr.backward(dr.sum(f, axis=None))
    g = float(dr.grad(params['density.value'])[0])
    h = 1e-4
    fd = (eval_fakefur(e, l, dict(DEFAULTS, density=2 + h, exponent=30.0)).sum()
          - eval_fakefur(e, l, dict(DEFAULTS, density=2 - h, exponent=30.0)).sum()) / (2 * h)
    assert abs(g - fd) < 1e-3 * abs(fd) + 1e-6


# -- bad input -----------------------------------------------------------------------

BAD = [
    ({'density': -1.0}, r'"density" must be >= 0, got a value of -1'),
    ({'hair_area': -0.1}, r'"hair_area" must be >= 0'),
    ({'length': -1.0, 'radius_base': 0.1, 'radius_tip': 0.1}, r'"length" must be >= 0'),
    ({'length': 1.0, 'radius_base': -0.1, 'radius_tip': 0.1}, r'"radius_base" must be >= 0'),
    ({'length': 1.0, 'radius_base': 0.1, 'radius_tip': -0.1}, r'"radius_tip" must be >= 0'),
    ({'exponent': -2.0}, r'"exponent" must be >= 0'),
    ({'shadow': 1.5}, r'"shadow" must be in \[0, 1\], got a value of 1.5'),
    ({'shadow': -0.1}, r'"shadow" must be in \[0, 1\]'),
    ({'surface_attenuation': 2.0}, r'"surface_attenuation" must be in \[0, 1\]'),
    ({'hair_count': 0.5}, r'"hair_count" must be 0 .* or >= 1, got 0.5'),
    ({'hair_count': -3}, r'"hair_count" must be 0'),
    ({'tangent_space': 'object'},
     r'"tangent_space" must be one of local, world, comb, got "object"'),
    ({'hair_shadow': 'deep'}, r'"hair_shadow" must be one of depth, goldman, got "deep"'),
    ({'lift': 30.0}, r'"lift" applies only with tangent_space "comb" \(this one is "local"\)'),
    ({'tangent_space': 'comb', 'lift': 95.0}, r'"lift" must be in \[0, 90\], got a value of 95'),
    ({'hair_area': 0.1, 'length': 1.0}, r'either "hair_area" or "length"'),
    ({'length': 1.0, 'radius_base': 0.1}, r'missing "radius_tip"'),
    ({'surface_cos_min': 0.5, 'surface_cos_max': 0.2},
     r'"surface_cos_min" \(0.5\) must be <= "surface_cos_max" \(0.2\)'),
    ({'tangent': 2.0}, r'"tangent" must be a 3-vector'),
    ({'density': {'type': 'checkerboard', 'color0': 1.0, 'color1': -2.0}},
     r'"density" must be >= 0, got a texture value of -2'),
    ({'densty': 1.0}, r'densty'),
    ({'spread': 40.0}, r'"spread" must be in \[0, 30\], got a value of 40'),
]


@pytest.mark.parametrize('config,message', BAD, ids=[list(c[0])[0] + str(i)
                                                     for i, c in enumerate(BAD)])
def test_bad_input(variant_llvm_ad_rgb, config, message):
    with pytest.raises(Exception, match=message):
        mi.load_dict(dict({'type': 'fakefur'}, **config))


def test_bad_bitmap_values(variant_llvm_ad_rgb, tmp_path):
    img = np.full((4, 4, 1), 0.5, dtype=np.float32)
    img[1, 2] = -0.25
    path = str(tmp_path / 'shadow.exr')
    mi.Bitmap(img).write(path)
    with pytest.raises(Exception, match=r'"shadow" must be in \[0, 1\], got a texture value '
                                        r'of -0.25'):
        mi.load_dict({'type': 'fakefur', 'shadow': {'type': 'bitmap', 'filename': path,
                                                    'raw': True}})


# -- the LLVM check ---------------------------------------------------------------------

def test_llvm_backend_usable():
    """This machine's Dr.Jit finds an LLVM that runs fakefur (install libllvm19)."""
    assert fakefur_mi.llvm_problem() is None


def test_llvm_too_old_is_one_sentence(monkeypatch):
    from fakefur_mi import llvm
    monkeypatch.setattr(llvm.dr.detail, 'llvm_version', lambda: (15, 0, 7))
    msg = llvm.llvm_problem()
    assert 'LLVM 15.0.7' in msg and 'libllvm19' in msg and msg.count('.') <= 6
    with pytest.raises(fakefur_mi.LLVMError, match='fakefur: Dr.Jit is using LLVM 15.0.7'):
        llvm.check_llvm('llvm_ad_rgb')
    llvm.check_llvm('scalar_rgb')  # scalar variants do not need LLVM


# -- multiple scattering: energy conservation --------------------------------------

MS_WI = [(0.0, 0.0, 1.0), (0.9, -0.3, 0.3), (0.0, 0.999, 0.0447)]


@pytest.mark.parametrize('density', [0.1, 1.0, 10.0, 100.0])
def test_multiple_scattering_white_furnace(variant_llvm_ad_rgb, density):
    """A coat that absorbs nothing returns all the light (the default model), within the
    accuracy of its quadratures: 0.99 to 1.005, for D A_h 0.015 to 15, shadow 0 and 0.5,
    hair_count 100 and 0, tangents lying in the skin to standing up; Goldman's single
    scattering on the same coats returns far less."""
    dirs, d_omega = hemisphere_grid(160, 320)
    white = {'type': 'fakefur', 'hair_color': 1.0, 'skin_color': 1.0, 'specular_color': 1.0,
             'kd_skin': 1.0, 'density': density}
    single = []
    for shadow in (0.0, 0.5):
        for count in (100, 0):
            for t in ([1, 0, 0.2], [0.3, -1, 0.2], [0, 0.1, 1], [1, 1, 3]):
                cfg = dict(white, shadow=shadow, hair_count=count, tangent=t)
                ms = mi.load_dict(cfg)
                ss = mi.load_dict(dict(cfg, multiple_scattering=False))
                for wi in MS_WI:
                    e = np.array(wi) / np.linalg.norm(wi)
                    a = albedo(ms, e, dirs, d_omega)
                    assert np.all((a > 0.99) & (a < 1.005)), (cfg, wi, a)
                    single.append(albedo(ss, e, dirs, d_omega)[0])
    print(f'density {density}: single scattering {min(single):.3f} to {max(single):.3f}')
    if density >= 1.0:
        assert min(single) < 0.85  # what multiple scattering brings back


PASSIVE_WI = [(math.sin(math.radians(a)) * math.cos(math.radians(b)),
               math.sin(math.radians(a)) * math.sin(math.radians(b)), math.cos(math.radians(a)))
              for a in (0, 60, 80, 86, 89.8) for b in (0, 135, 225)]


@pytest.mark.parametrize('config', [
    dict(ks=0.8, kd=0.2, exponent=100.0),   # the issue's grazing case (1.018 before)
    dict(ks=0.8, kd=0.2, exponent=0.0, density=100.0, shadow=0.0, tangent=[0, 0, 1]),
    dict(ks=0.8, kd=0.2, exponent=10.0, density=100.0, shadow=0.0, tangent=[0, 0, 1]),
    dict(ks=0.8, kd=0.2, exponent=5.0, density=0.3, shadow=0.0, tangent=[1, 1, 3]),
    dict(ks=0.5, kd=0.5, exponent=20.0, density=3.0, tangent=[0.3, 0.5, 0.8]),
    dict(ks=0.8, kd=0.2, exponent=100.0, density=3.0, tangent=[1, 0, 0.5], spread=20.0),
])
def test_multiple_scattering_is_passive(variant_llvm_ad_rgb, config):
    """A white coat returns at most the light it gets, up to its quadratures' error
    (at most 1.0103 over MODEL.md's search of exponents 0 to 1000, tangents, densities
    and grazing views): the highlight's rule follows the lobe where the skin cuts it."""
    white = {'type': 'fakefur', 'hair_color': 1.0, 'skin_color': 1.0, 'specular_color': 1.0,
             'kd_skin': 1.0}
    bsdf = mi.load_dict(dict(white, **config))
    dirs, d_omega = hemisphere_grid(384, 768)
    got = [albedo(bsdf, np.array(wi), dirs, d_omega)[0] for wi in PASSIVE_WI]
    assert max(got) <= 1.011, (config, max(got), PASSIVE_WI[int(np.argmax(got))])


def test_multiple_scattering_furnace_render(variant_llvm_ad_rgb):
    """The issue's furnace: a sphere in a white environment, path tracing, max_depth 64."""
    def value(ms):
        scene = mi.load_dict({
            'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 64},
            'sensor': {'type': 'perspective', 'fov': 30,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': 32, 'height': 32,
                                'rfilter': {'type': 'box'}}},
            'ball': {'type': 'sphere', 'bsdf': {
                'type': 'fakefur', 'hair_color': 1.0, 'skin_color': 1.0, 'kd_skin': 1.0,
                'density': 10.0, 'tangent': [1, 0, 0.2], 'multiple_scattering': ms}},
            'sky': {'type': 'constant', 'radiance': 1.0}})
        img = np.array(mi.render(scene, spp=256, seed=1)).mean(axis=2)
        return img[12:20, 12:20].mean()  # the face-on centre
    ss, ms = value(False), value(True)
    print(f'furnace render: single scattering {ss:.3f}, multiple scattering {ms:.3f}')
    assert 0.97 < ms < 1.04 and ss < 0.5


def test_multiple_scattering_is_off_exactly(variant_llvm_ad_rgb):
    """multiple_scattering false is MODEL.md's model: the numpy twin without the term."""
    rng = np.random.default_rng(5)
    e, l = upper_dirs(rng, 500), upper_dirs(rng, 500)
    for cfg in ({}, {'density': 12.0, 'shadow': 0.9}, {'hair_count': 0, 'exponent': 80.0}):
        bsdf = mi.load_dict(dict(cfg, type='fakefur', multiple_scattering=False))
        got = np.array(bsdf.eval(mi.BSDFContext(), interaction(e),
                                 mi.Vector3f(l.T.astype(np.float32)))).T
        want = eval_fakefur(e, l, dict(DEFAULTS, multiple_scattering=False, **cfg))
        assert np.allclose(got, want, rtol=1e-3, atol=1e-6)
        # with the term on, the coat's hair is the fibre (half its diffuse light goes
        # up: Goldman's hair with K_d / 2), and the term only adds light to that
        ms = mi.load_dict(dict(cfg, type='fakefur'))
        with_ms = np.array(ms.eval(mi.BSDFContext(), interaction(e),
                                   mi.Vector3f(l.T.astype(np.float32)))).T
        fibre = eval_fakefur(e, l, dict(DEFAULTS, multiple_scattering=False, **cfg,
                                        kd=0.5 * DEFAULTS['kd']))
        assert np.all(with_ms >= fibre - 1e-3 * fibre - 1e-6)
        assert np.any(with_ms > fibre * 1.01)


# -- the shadow at depth (docs/MODEL.md, "The shadow at depth") -------------------

@pytest.mark.parametrize('hair_count, tol', [(0.0, 2e-4), (7.0, 0.05), (100.0, 4e-3)])
def test_depth_shadow_is_the_first_hairs_mean_transmittance(variant_llvm_ad_rgb, hair_count,
                                                            tol):
    """model.core.depth_shadow against the expectation it states, integrated over the
    first hair's depth u with 20,000 midpoints in float64. n = 0 (Poisson): u has the
    density x_E e^(-x_E u) / alpha(E) and the light reaches it through e^(-y u), y = 2 s
    x_L, which the closed form is exactly. n >= 1 hairs, each meeting the view above
    depth u with probability x_E u / n and the light's path with y u / n: the first
    hair's density is x_E (1 - x_E u / n)^(n-1) and the other n - 1 let the light
    through with (1 - y u / n)^(n-1); the closed form takes the two binomials as one,
    off by O(1/n): measured 0.3 % at n = 100, 4.4 % at n = 7 (18 % at n = 2)."""
    from fakefur_mi.model.core import depth_shadow
    rng = np.random.default_rng(3)
    x_e = np.concatenate([rng.uniform(0, 20, 300), [0.0, 1e-6, 1e-3, 50.0, 1e4]])
    x_l = np.concatenate([rng.uniform(0, 20, 300), [3.0, 0.0, 2.0, 1e-3, 1.0]])
    s = rng.uniform(0, 1, len(x_e))
    u = (np.arange(20000) + 0.5) / 20000
    n = hair_count
    want = []
    for xe, xl, ss in zip(x_e, x_l, s):
        y = 2 * ss * xl
        if n == 0:
            dens, light = np.exp(-xe * u), np.exp(-y * u)
        else:
            dens = np.clip(1 - xe * u / n, 0, 1) ** (n - 1)
            light = np.clip(1 - y * u / n, 0, 1) ** (n - 1)
        want.append(np.sum(dens * light) / np.sum(dens))
    got = np.array(depth_shadow(mi.Float(s), mi.Float(x_e), mi.Float(x_l), hair_count))
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got - want)) < tol, np.max(np.abs(got - want))


def test_depth_shadow_is_goldmans_where_the_coat_is_sparse(variant_llvm_ad_rgb):
    """To first order in the coat's density the shadow at depth is Goldman's 1 - s x_L
    (s = 1/2 the coat's own), and it falls far below Goldman's 1 - s alpha(L) -> 1 - s
    where the coat is dense: the hair seen then sits deep."""
    from fakefur_mi.model.core import depth_shadow
    s = np.array([0.5, 0.2, 0.9])
    for x in (1e-3, 1e-2):
        got = np.array(depth_shadow(mi.Float(s), mi.Float(x), mi.Float(2 * x), 0.0))
        assert np.allclose(got, 1 - s * 2 * x, atol=3 * (3 * x) ** 2)
    dense = np.array(depth_shadow(mi.Float(0.5), mi.Float(10.0), mi.Float(10.0), 0.0))
    assert np.isclose(dense[0], 0.5 * (1 - math.exp(-20)) / (1 - math.exp(-10)), rtol=1e-5)
    assert dense[0] < 0.51 and 1 - 0.5 * (1 - math.exp(-10)) > 0.5


def test_hair_shadow_goldman_is_the_case_studys_model(variant_llvm_ad_rgb):
    """hair_shadow goldman is MODEL.md's 1 - s alpha(L) (the twin), depth the shadow at
    depth (the twin); in a dense coat seen at a grazing angle the hair seen sits at the
    top and is lit brighter than Goldman's, seen face-on under a grazing light it sits
    deep and is darker."""
    rng = np.random.default_rng(8)
    e, l = upper_dirs(rng, 300), upper_dirs(rng, 300)
    cfg = dict(density=100.0, multiple_scattering=False, kd=1.0, ks=0.0,
               surface_attenuation=0.0, tangent=[0.0, 0.0, 1.0])
    bsdfs = {kind: mi.load_dict(dict(cfg, type='fakefur', hair_shadow=kind))
             for kind in ('goldman', 'depth')}
    for kind, bsdf in bsdfs.items():
        assert_close(jit_eval(bsdf, e, l), eval_fakefur(e, l, dict(DEFAULTS, hair_shadow=kind,
                                                                    **cfg)))
    graze, face = np.array([[0.995, 0.0, 0.0999]]), np.array([[0.0, 0.0, 1.0]])
    graze = graze / np.linalg.norm(graze)
    up = np.array([[0.6, 0.0, 0.8]])
    assert jit_eval(bsdfs['depth'], graze, up)[0, 0] > 1.5 * jit_eval(bsdfs['goldman'], graze,
                                                                       up)[0, 0]
    assert jit_eval(bsdfs['depth'], up, graze)[0, 0] < 0.5 * jit_eval(bsdfs['goldman'], up,
                                                                       graze)[0, 0]


# -- the hairs' spread about the tangent ---------------------------------------

def vmf_mean_sine(theta, sigma_degrees, nodes=4000, azimuths=256):
    """E|X x T'| for X at theta from T = N and T' von Mises-Fisher about it with
    concentration 1 / sigma^2, by a midpoint rule in the law's inverse CDF (w = T'.T)
    and in azimuth: independent of the kernel's closed form."""
    k = 1.0 / math.radians(sigma_degrees) ** 2
    u = (np.arange(nodes) + 0.5) / nodes
    w = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * k)) / k
    phi = (np.arange(azimuths) + 0.5) / azimuths * 2.0 * math.pi
    r = np.sqrt(np.maximum(1.0 - w * w, 0.0))
    t = np.stack([np.outer(r, np.cos(phi)), np.outer(r, np.sin(phi)),
                  np.outer(w, np.ones_like(phi))], -1).reshape(-1, 3)
    x = np.array([math.sin(theta), 0.0, math.cos(theta)])
    return np.linalg.norm(np.cross(t, x), axis=1).mean()


@pytest.mark.parametrize('sigma, tol', [(5.0, 3e-3), (20.0, 5e-3), (30.0, 0.016)])
def test_spread_sine_is_the_mean_over_the_hairs(variant_llvm_ad_rgb, sigma, tol):
    """The kernel's E|X x T'| (what x(V) and the diffuse lobe take over a spread coat)
    against the von Mises-Fisher mean by quadrature, from X along the hair to across it:
    within the fit's stated accuracy (MODEL.md, "A spread of hair directions")."""
    from fakefur_mi.model import core
    thetas = np.radians([0.0, 2.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 75.0, 90.0])
    want = np.array([vmf_mean_sine(th, sigma) for th in thetas])
    d = core.spread_variance(mi.Float(sigma))
    got = np.array(core.spread_sine(mi.Float(np.sin(thetas)), mi.Float(np.cos(thetas)), d))
    assert np.all(np.abs(got / want - 1.0) <= tol), (got / want - 1.0)


def test_spread_zero_is_todays_coat(variant_llvm_ad_rgb):
    """spread 0 renders exactly the coat without it (the spread's path at d = 0)."""
    rng = np.random.default_rng(31)
    e, l = upper_dirs(rng, 3000), upper_dirs(rng, 3000)
    base = {'type': 'fakefur', 'density': 20.0, 'tangent': [1.0, 0.3, 0.4],
            'length': 0.08, 'radius_base': 2e-4, 'radius_tip': 1e-4}
    a = jit_eval(mi.load_dict(base), e, l)
    b = jit_eval(mi.load_dict(dict(base, spread=0.0)), e, l)
    assert np.array_equal(a, b)


def test_spread_widens_the_highlight_and_keeps_its_energy(variant_llvm_ad_rgb):
    """Over a spread coat the highlight's peak falls and its lobe widens, while its
    integral over L (glossy only, a coat too thin to shadow) against the mean of the
    unspread lobe over 3000 hairs drawn from the von Mises-Fisher law (the numpy twin's
    hair, each with its own |E x T'|) is as MODEL.md measures it: within 5 % with the
    view 60 degrees from the hair, up to 16 % over at 85 (the closed form's cone gain);
    the forward glint (kappa = -1) does not widen."""
    rng = np.random.default_rng(32)
    sigma, p, d_ah = 20.0, 60.0, 1e-6
    t0 = np.array([1.0, 0.0, 0.5]) / math.sqrt(1.25)   # the hair at 63 degrees from N
    up = np.array([0.0, 0.0, 1.0]) - t0[2] * t0
    up /= np.linalg.norm(up)
    side = np.cross(t0, up)
    coat = {'type': 'fakefur', 'kd': 0.0, 'ks': 1.0, 'exponent': p, 'density': d_ah,
            'hair_area': 1.0, 'tangent': list(t0), 'multiple_scattering': False}
    spread = mi.load_dict(dict(coat, spread=sigma))
    plain = mi.load_dict(coat)
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.GlossyReflection)
    n = 20000
    l = upper_dirs(rng, n)
    k = 1.0 / math.radians(sigma) ** 2
    hairs = 3000
    u = rng.random(hairs)
    w = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * k)) / k
    phi = rng.random(hairs) * 2.0 * math.pi
    r = np.sqrt(1.0 - w * w)
    tangents = (np.outer(r * np.cos(phi), up) + np.outer(r * np.sin(phi), side)
                + np.outer(w, t0))
    prm = dict(DEFAULTS, kd=0.0, ks=1.0, exponent=p)
    f_surf = 1 + (smoothstep(0.0, 0.25, l[:, 2]) - 1)
    for theta_e in (60.0, 85.0):
        th = math.radians(theta_e)
        e1 = math.cos(th) * t0 + math.sin(th) * (0.6 * up + 0.8 * side)
        e = np.tile(e1, (n, 1))
        got = jit_eval(spread, e, l, ctx)[:, 0]
        mean = np.zeros(n)
        for t in tangents:
            fdir, _, psi_s = reference_hair(e, l, t, prm, spread=False)
            x = d_ah * np.linalg.norm(np.cross(e1, t)) / e1[2]
            mean += x * fdir * psi_s[:, 0] * f_surf
        mean /= hairs
        lo, hi = (0.95, 1.05) if theta_e == 60.0 else (1.0, 1.16)
        assert lo < got.mean() / mean.mean() < hi, (theta_e, got.mean(), mean.mean())
        assert got.max() < jit_eval(plain, e, l, ctx)[:, 0].max()
    # forward: L on the far side of the hair from E, at the mirror angle
    from fakefur_mi.model import core
    kappa = mi.Float(-1.0)
    assert float(dr.slice(core.spread_exponent(mi.Float(p), core.spread_variance(
        mi.Float(sigma)), kappa))) == pytest.approx(p)
