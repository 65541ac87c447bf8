"""Explicit strands (fakefur_mi.strands) and the fakefur_strand BSDF."""

import math
import os

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import measure
from fakefur_numpy import DEFAULTS, alpha, eval_strand, eval_strand_fibre, longitudinal_lobe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def strands(variant_llvm_ad_rgb):
    import fakefur_mi.strands as S
    return S


def test_grow_counts_and_places_roots(strands):
    """A Poisson number of roots, uniform by area, on the surface, along T."""
    patch = mi.load_dict({'type': 'rectangle', 'to_world': mi.ScalarTransform4f().scale(2)})
    st = strands.grow(patch, 500.0, 0.2, 0.01, 0.005, seed=3, tangent=(1, 0, 1))
    expected = 500.0 * 16
    assert abs(len(st) - expected) < 5 * math.sqrt(expected)
    assert np.allclose(st.roots[:, 2], 0, atol=1e-5)
    h, _, _ = np.histogram2d(st.roots[:, 0], st.roots[:, 1], bins=4, range=[[-2, 2], [-2, 2]])
    chi2 = ((h - h.mean()) ** 2 / h.mean()).sum()
    assert chi2 < 45  # 15 degrees of freedom: uniform (p ~ 1e-4 at 45)
    assert np.allclose(st.tangents, np.array([1, 0, 1]) / math.sqrt(2), atol=1e-5)
    assert np.allclose(st.tips, st.roots + 0.2 * st.tangents)
    assert math.isclose(st.hair_area, 0.2 * 0.015)


def test_grow_follows_the_mesh_hair_direction(strands):
    """On the Dachshund, each root takes the interpolated vertex_hair direction."""
    from fakefur_mi.scenes import dachshund
    mesh = mi.load_dict({'type': 'ply', 'filename': dachshund.MESH})
    st = strands.grow(mesh, 20.0, 0.3, 4e-4, 2e-4, seed=1)
    area = float(dr.slice(mesh.surface_area()))
    assert abs(len(st) - 20 * area) < 5 * math.sqrt(20 * area)
    p = st.roots.astype(np.float64)
    # the nearest surface point's hair direction, found independently of grow's rays
    import test_scenes
    mp, _ = test_scenes.read_ply(dachshund.MESH)
    verts = np.stack([mp['x'], mp['y'], mp['z']], 1)
    hair = np.stack([mp['hair_x'], mp['hair_y'], mp['hair_z']], 1)
    idx = np.argmin(((p[:200, None, :] - verts[None]) ** 2).sum(-1), axis=1)
    cos = np.sum(st.tangents[:200] * hair[idx], axis=1)
    assert np.median(cos) > 0.99 and np.mean(cos > 0.9) > 0.95


def test_grow_spreads_the_hairs_by_von_mises_fisher(strands):
    """With ``spread`` sigma the directions about T follow the von Mises-Fisher law of
    concentration 1 / sigma^2: E[T'.T] = coth(k) - 1/k and E[(T'.T)^2] = 1 - d (MODEL.md)
    within 5 standard errors, the azimuth about T uniform (chi2 over 8 bins); hairs
    turned into the skin are mirrored out of it."""
    patch = mi.load_dict({'type': 'rectangle', 'to_world': mi.ScalarTransform4f().scale(2)})
    sigma = 20.0
    st = strands.grow(patch, 2000.0, 0.2, 0.01, 0.005, seed=4, tangent=(0, 0, 1),
                      spread=sigma)
    w = st.tangents[:, 2].astype(np.float64)
    k = 1.0 / math.radians(sigma) ** 2
    m1 = 1.0 / math.tanh(k) - 1.0 / k
    d = 2.0 * m1 / k
    n = len(w)
    assert abs(w.mean() - m1) < 5 * w.std() / math.sqrt(n)
    assert abs((w * w).mean() - (1.0 - d)) < 5 * (w * w).std() / math.sqrt(n)
    az = np.arctan2(st.tangents[:, 1], st.tangents[:, 0])
    h, _ = np.histogram(az, bins=8, range=(-math.pi, math.pi))
    assert ((h - h.mean()) ** 2 / h.mean()).sum() < 30  # 7 degrees of freedom
    lying = strands.grow(patch, 2000.0, 0.2, 0.01, 0.005, seed=5, tangent=(1, 0, 0.1),
                         spread=sigma)
    assert lying.tangents[:, 2].min() >= 0.0
    assert np.allclose(np.linalg.norm(lying.tangents, axis=1), 1.0, atol=1e-5)


def test_write_linearcurve(strands, tmp_path):
    patch = mi.load_dict({'type': 'rectangle'})
    st = strands.grow(patch, 50.0, 0.5, 0.02, 0.01, seed=0, tangent=(0, 0, 1))
    curves, tang = tmp_path / 'c.txt', tmp_path / 't.npy'
    strands.write(st, curves, tang)
    blocks = curves.read_text().strip().split('\n\n')
    assert len(blocks) == len(st)
    first = np.array([l.split() for l in blocks[0].splitlines()], dtype=float)
    assert first.shape == (2, 4)
    assert np.allclose(first[0, :3], st.roots[0], atol=1e-5) and first[0, 3] == 0.02
    assert np.allclose(first[1, :3], st.tips[0], atol=1e-5) and first[1, 3] == 0.01
    assert np.allclose(np.load(tang), st.tangents)
    shape = mi.load_dict({'type': 'linearcurve', 'filename': str(curves)})
    assert shape.primitive_count() == len(st)


@pytest.mark.parametrize('density,tangent,spread', [(40.0, (1, 1, 3), 0.0),
                                                    (120.0, (1, 0, 0.3), 0.0),
                                                    (250.0, (0, 1, 0.6), 0.0),
                                                    (120.0, (0.3, 0, 1), 20.0)])
def test_opacity_matches_geometry(strands, tmp_path, density, tangent, spread):
    """The fraction of rays meeting a strand on a flat patch is alpha(E) of MODEL.md,
    from 0 to 85 degrees, within the measurement's Monte Carlo error (4 sigma).

    Mitsuba's round curves end in spheres, which MODEL.md's silhouette A_h = l (r_b +
    r_t) leaves out: the expectation adds their projected area, two half discs
    pi (r_b^2 + r_t^2) / 2, to the hair's (under 10 % of it, checked), and views
    within 17 degrees of end-on, where the caps make most of the silhouette, are
    left out. The hairs
    are 3/1000 of their length thick: much thinner ones meet the limit of float32
    curve intersection, which moves a thin curve's silhouette by about 1 %. With a
    ``spread`` the strands are grown with it and alpha takes the mean |V x T'|."""
    half_patch, half_region = 20.0, 8.0  # margin > length * tan(85 deg)
    length, rb, rt = 1.0, 0.003, 0.003
    patch = {'type': 'rectangle', 'to_world': mi.ScalarTransform4f().scale(half_patch)}
    st = strands.grow(mi.load_dict(patch), density, length, rb, rt, seed=2, tangent=tangent,
                      spread=spread)
    strands.write(st, tmp_path / 'c.txt', tmp_path / 't.npy')
    scene = mi.load_dict({'type': 'scene', 'skin': patch,
                          'fur': {'type': 'linearcurve', 'filename': str(tmp_path / 'c.txt')}})
    t = np.array(tangent, float) / np.linalg.norm(tangent)
    prm = dict(DEFAULTS, density=density, hair_area=st.hair_area, hair_count=0)
    if spread:
        prm['spread'] = spread
    caps = math.pi * (rb ** 2 + rt ** 2) / 2
    for theta in (0, 30, 60, 80, 85):
        for phi in (0, 90, 200):
            th, ph = math.radians(theta), math.radians(phi)
            v = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
            if np.linalg.norm(np.cross(v, t)) < 0.3:
                continue  # nearly end-on: the caps, not the hair, make the silhouette
            f, se = measure.measured_coverage(scene, v, half_region, 200000, seed=theta + phi)
            a = alpha(v[None], t, prm)[0]          # MODEL.md
            x = -math.log(1 - a)
            x_caps = density * caps / v[2]
            assert x_caps < 0.1 * x  # the caps are a correction, not the measurement
            expected = 1 - math.exp(-(x + x_caps))
            assert abs(f - expected) < 4.0 * max(se, 1e-4), (theta, phi, f, a, expected, se)


@pytest.mark.parametrize('normalization', ['goldman', 'fibre'])
def test_strand_bsdf_eval(variant_llvm_ad_rgb, tmp_path, normalization):
    """fakefur_strand's eval is f_dir (psi_d + psi_s) with the strand's own tangent
    (goldman), or the fibre-normalised hair (fibre), against the numpy twin."""
    rng = np.random.default_rng(4)
    tangents = rng.normal(size=(5, 3))
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    np.save(tmp_path / 't.npy', tangents.astype(np.float32))
    prm = dict(DEFAULTS, kd=0.4, ks=0.6, exponent=35.0, reflect=0.8, transmit=0.3,
               hair_color=(0.7, 0.4, 0.2), specular_color=(0.9, 0.9, 1.0))
    bsdf = mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 't.npy'),
                         'kd': 0.4, 'ks': 0.6, 'exponent': 35.0, 'reflect': 0.8,
                         'transmit': 0.3,
                         'hair_color': {'type': 'rgb', 'value': [0.7, 0.4, 0.2]},
                         'specular_color': {'type': 'rgb', 'value': [0.9, 0.9, 1.0]},
                         'normalization': normalization})
    twin = eval_strand if normalization == 'goldman' else eval_strand_fibre
    n = 3000
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    l = rng.normal(size=(n, 3))
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    prim = rng.integers(0, 5, n)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
    si.wi = mi.Vector3f(e.T.astype(np.float32))
    si.prim_index = mi.UInt32(prim.astype(np.uint32))
    f = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(l.T.astype(np.float32)))).T
    ref = np.concatenate([twin(e[prim == k], l[prim == k], tangents[k], prm)
                          for k in range(5)])
    order = np.concatenate([np.nonzero(prim == k)[0] for k in range(5)])
    tol = 1e-3 * np.abs(ref) + 1e-6 * np.abs(ref).max()
    assert np.all(np.abs(f[order] - ref) <= tol)
    pdf = np.array(bsdf.pdf(mi.BSDFContext(), si, mi.Vector3f(l.T.astype(np.float32))))
    if normalization == 'goldman':
        assert np.allclose(pdf, 1 / (4 * math.pi))
        return
    # the fibre's mixture: uniform sphere and the highlight's lobe, by their albedos
    w_s, w_d = 0.6 * np.mean([0.9, 0.9, 1.0]), 0.4 * np.mean([0.7, 0.4, 0.2])
    p_spec = w_s / (w_s + w_d)
    lobe = np.concatenate([
        longitudinal_lobe(e[prim == k] @ tangents[k],
                          np.linalg.norm(np.cross(e[prim == k], tangents[k]), axis=1),
                          l[prim == k] @ tangents[k],
                          np.linalg.norm(np.cross(l[prim == k], tangents[k]), axis=1), 1 / 35)
        for k in range(5)])
    expect = (1 - p_spec) / (4 * math.pi) + p_spec * lobe / (2 * math.pi)
    assert np.allclose(pdf[order], expect, rtol=1e-3, atol=1e-6 * expect.max())


def sphere_of_directions(t, n_theta=20001, n_phi=12):
    """Directions on a grid of longitude theta (from the plane normal to t) and azimuth
    phi around t, and the quadrature weights of the sphere (sum 4 pi)."""
    t = np.asarray(t, np.float64) / np.linalg.norm(t)
    a = np.cross(t, [1.0, 0, 0] if abs(t[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(t, a)
    theta = np.linspace(-math.pi / 2, math.pi / 2, n_theta)
    w_theta = np.full(n_theta, theta[1] - theta[0]) * np.cos(theta)
    w_theta[[0, -1]] *= 0.5
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    th, ph = np.meshgrid(theta, phi, indexing='ij')
    dirs = (np.sin(th)[..., None] * t + np.cos(th)[..., None] *
            (np.cos(ph)[..., None] * a + np.sin(ph)[..., None] * b))
    w = (w_theta[:, None] * np.full(n_phi, 2 * math.pi / n_phi)[None, :])
    return dirs.reshape(-1, 3), w.ravel()


@pytest.mark.parametrize('exponent', [0.0, 2.0, 20.0, 150.0, 2000.0])
def test_fibre_hair_returns_what_reaches_it(variant_llvm_ad_rgb, tmp_path, exponent):
    """The fibre-normalised hair scatters into the whole sphere exactly K_d C_h + K_s C_p
    of the light, for every E (quadrature over L of the plugin's eval); with rho < 1
    less; MODEL.md's (goldman) hair about 2 K_d C_h + K_s."""
    rng = np.random.default_rng(int(exponent) + 1)
    t = np.array([0.3, -0.5, 0.81])
    np.save(tmp_path / 't.npy', t[None].astype(np.float32))
    dirs, w = sphere_of_directions(t)
    assert abs(w.sum() - 4 * math.pi) < 1e-6
    colour, kd, ks = np.array([1.0, 0.6, 0.25]), 0.55, 0.45

    def albedo(e, **extra):
        bsdf = mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 't.npy'),
                             'kd': kd, 'ks': ks, 'exponent': exponent,
                             'hair_color': {'type': 'rgb', 'value': list(colour)},
                             **extra})
        n = len(dirs)
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0),
                                 mi.Vector3f(0, 0, 1))
        si.wi = mi.Vector3f(np.tile(e, (n, 1)).T.astype(np.float32))
        f = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(dirs.T.astype(np.float32))))
        return (f.T * w[:, None]).sum(axis=0)

    for _ in range(3):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        fibre = albedo(e, normalization='fibre')
        assert np.allclose(fibre, kd * colour + ks, rtol=2e-3), (e, fibre)
        dim = albedo(e, normalization='fibre', reflect=0.7, transmit=0.4)
        assert np.all(dim < fibre)
    goldman = albedo(e)  # MODEL.md's hair: its diffuse part, 2 K_d C_h, counts twice
    assert np.all(goldman >= 2 * kd * colour) and goldman[0] > fibre[0]


def test_a_non_absorbing_strand_coat_returns_all_light_in_a_white_furnace(strands, tmp_path):
    """Fibre-normalised white hair (K_d + K_s = 1) over a white skin in a white
    environment, all bounces (Russian roulette from depth 32): 1 within Monte Carlo
    error; MODEL.md's hair (goldman) gains light, as the energy issue measured."""
    st = strands.grow(mi.load_dict({'type': 'sphere'}), 3000.0, 0.12, 0.004, 0.002,
                      tangent=(1, 0, 0.4), seed=5)
    strands.write(st, tmp_path / 'c.txt', tmp_path / 't.npy')
    means = {}
    for normalization in ('fibre', 'goldman'):
        scene = mi.load_dict({
            'type': 'scene',
            'integrator': {'type': 'path', 'max_depth': 256, 'rr_depth': 32},
            'sensor': {'type': 'perspective', 'fov': 34,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': 24, 'height': 24,
                                'rfilter': {'type': 'box'}}},
            'ball': {'type': 'sphere', 'bsdf': {'type': 'diffuse', 'reflectance': 1.0}},
            'coat': {'type': 'linearcurve', 'filename': str(tmp_path / 'c.txt'),
                     'bsdf': {'type': 'fakefur_strand', 'tangents': str(tmp_path / 't.npy'),
                              'kd': 0.5, 'ks': 0.5, 'exponent': 20.0,
                              'hair_color': 1.0, 'normalization': normalization}},
            'sky': {'type': 'constant', 'radiance': 1.0}})
        per_render = [float(np.array(mi.render(scene, spp=16, seed=k))[..., 1].mean())
                      for k in range(8)]
        means[normalization] = (np.mean(per_render),
                                np.std(per_render, ddof=1) / math.sqrt(len(per_render)))
    mean, se = means['fibre']
    assert se < 3e-3 and abs(mean - 1.0) < 4 * se, means
    assert means['goldman'][0] > 1.05, means


FIG4_COAT = ((0.637597, 0.287441, 0.177888), (1.0, 0.467784, 0.533276))


@pytest.mark.parametrize('colours, light, d_ah, tol', [
    (((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)), 'sky', 0.5, 0.01),
    (((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)), (45.0, 0.0), 0.5, 0.03),
    (FIG4_COAT, 'sky', 0.5, 0.07),
    (FIG4_COAT, 'sky', 3.8, 0.17)], ids=['white-sky', 'white-light', 'tan-sky', 'tan-sky-dense'])
def test_multiple_scattering_matches_fibre_strands_on_a_patch(strands, tmp_path, colours,
                                                                 light, d_ah, tol):
    """The coat with its multiple-scattering term against fibre strands grown from it, all
    bounces (depth 256), on a flat patch seen face-on (T (1, 1, 3)): per channel, the
    image means agree within ``tol`` plus 3 standard errors. The tolerances are the
    model's as measured on these coats (one-off, 2026-12-24; the matrix's cells are in
    benchmarks/results/validation_matrix.md): D A_h 0.5, white 0.0 % under the sky, 1.6 %
    under the light, tan 2-5.4 % low; D A_h 3.8, a real coat, tan 2 % low to 14 % high.
    Goldman's shadow, whose hair seen keeps half its light however deep it sits, made the
    dense tan coat 1.79-2.58 times the strands' (multiple_patch.md, before it)."""
    coat = measure.patch_coat(d_ah, *colours)
    curve, tangents = measure.grow_patch(mi, coat, str(tmp_path))
    scene = measure.patch_scene(mi, coat, 0, light, 256, 32)
    fake, _ = measure.patch_radiance(mi, scene, 16, 1)
    real, se = measure.patch_radiance(
        mi, strands.strand_scene(scene, 'skin', curve, tangents, normalization='fibre'),
        256, 2)
    assert np.all(np.abs(fake - real) <= tol * real + 3 * se), (fake / real, se / real)


@pytest.mark.parametrize('d_ah, view, light, tol', [(0.5, 0, (45.0, 0.0), 0.02),
                                                    (3.8, 0, (45.0, 0.0), 0.04),
                                                    (3.8, 45, (45.0, 180.0), 0.04),
                                                    (10.0, 60, (30.0, 90.0), 0.05)])
def test_single_scattering_matches_strands_in_a_dense_coat(strands, tmp_path, d_ah, view,
                                                            light, tol):
    """Single scattering (depth 2, multiple_scattering false) of the coat against
    Goldman's hair on strands grown from it, on the patch (T (1, 1, 3)), up to a real
    coat's density: the mean luminance within ``tol`` plus 3 standard errors. The shadow
    at depth is the first hair's; Goldman's 1 - s alpha(L) is 1.13-1.29 times the
    strands' at D A_h 3.8 and 0.65 at 10 in these setups (validation_matrix.md), and
    fails here."""
    lum = np.array([0.2126, 0.7152, 0.0722])
    coat = measure.patch_coat(d_ah, *FIG4_COAT)
    curve, tangents = measure.grow_patch(mi, coat, str(tmp_path))
    real = None
    for kind in ('depth', 'goldman'):
        scene = measure.patch_scene(mi, coat, view, light, 2, 32, multiple_scattering=False,
                                    hair_shadow=kind)
        fake, _ = measure.patch_radiance(mi, scene, 8, 1)
        if real is None:
            real, se = measure.patch_radiance(
                mi, strands.strand_scene(scene, 'skin', curve, tangents), 128, 2)
        ratio, err = (fake @ lum) / (real @ lum), 3 * (se @ lum) / (real @ lum)
        if kind == 'depth':
            assert abs(ratio - 1) <= tol + err, (ratio, err)
        elif d_ah > 1:
            assert abs(ratio - 1) > tol + err, (ratio, err)


@pytest.mark.parametrize('light', ['sky', (45.0, 90.0)])
def test_a_spread_coat_matches_strands_grown_with_it(strands, tmp_path, light):
    """Single scattering of a thin coat (D A_h 0.5, hair at 45 degrees) whose hairs spread
    by 20 degrees, against strands grown with the same law: within 6 % plus 3 standard
    errors (0.95-0.99 measured, MODEL.md); the parallel coat's model misses the spread
    strands' highlight under the sky by far more (it is a third of theirs)."""
    lum = np.array([0.2126, 0.7152, 0.0722])
    t = (math.sin(math.radians(45.0)), 0.0, math.cos(math.radians(45.0)))
    coat = measure.patch_coat(0.5, *FIG4_COAT, tangent=t, spread=20.0)
    curve, tangents = measure.grow_patch(mi, coat, str(tmp_path))
    scene = measure.patch_scene(mi, coat, 0, light, 2, 32, multiple_scattering=False)
    real, se = measure.patch_radiance(mi, strands.strand_scene(scene, 'skin', curve,
                                                               tangents), 64, 2)
    fake, _ = measure.patch_radiance(mi, scene, 8, 1)
    ratio, err = (fake @ lum) / (real @ lum), 3 * (se @ lum) / (real @ lum)
    assert abs(ratio - 1) <= 0.06 + err, (ratio, err)
    if light == 'sky':   # the highlight alone: the parallel model misses the spread's
        glossy = dict(kd=0.0, kd_skin=0.0)
        flat = measure.patch_scene(mi, dict(coat, spread=0.0), 0, light, 2, 32,
                                   multiple_scattering=False, **glossy)
        spread = measure.patch_scene(mi, coat, 0, light, 2, 32, multiple_scattering=False,
                                     **glossy)
        real_g, _ = measure.patch_radiance(mi, strands.strand_scene(spread, 'skin', curve,
                                                                    tangents), 64, 3)
        flat_g, _ = measure.patch_radiance(mi, flat, 8, 4)
        spread_g, _ = measure.patch_radiance(mi, spread, 8, 4)
        assert (flat_g @ lum) < 0.5 * (real_g @ lum)
        assert abs((spread_g @ lum) / (real_g @ lum) - 1) < 0.15


@pytest.mark.parametrize('extra', [{}, {'normalization': 'fibre'},
                                   {'normalization': 'fibre', 'exponent': 150.0, 'ks': 0.8},
                                   {'normalization': 'fibre', 'exponent': 0.0},
                                   {'normalization': 'fibre', 'kd': 0.0}],
                         ids=['goldman', 'fibre', 'fibre-p150', 'fibre-p0', 'fibre-kd0'])
def test_strand_bsdf_chi2(variant_llvm_ad_rgb, tmp_path, extra):
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
    np.save(tmp_path / 't.npy', np.array([[0.3, 0.5, 0.81]], np.float32))
    sample_func, pdf_func = BSDFAdapter(
        'fakefur_strand', {'type': 'fakefur_strand', 'tangents': str(tmp_path / 't.npy'),
                           **extra},
        wi=mi.ScalarVector3f(0.48, 0.6, 0.64))
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                         sample_dim=3, ires=16)
    assert chi2.run(), chi2.messages


def test_strand_bsdf_bad_input(variant_llvm_ad_rgb, tmp_path):
    with pytest.raises(Exception, match='"tangents" .* is required'):
        mi.load_dict({'type': 'fakefur_strand'})
    with pytest.raises(Exception, match='does not exist'):
        mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 'no.npy')})
    np.save(tmp_path / 'bad.npy', np.zeros((4, 2), np.float32))
    with pytest.raises(Exception, match=r'must hold an \(N, 3\) array'):
        mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 'bad.npy')})
    np.save(tmp_path / 'ok.npy', np.zeros((4, 3), np.float32))
    with pytest.raises(Exception, match='"normalization" must be one of goldman, fibre'):
        mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 'ok.npy'),
                      'normalization': 'energy'})
    with pytest.raises(Exception, match='"kd" must be >= 0'):
        mi.load_dict({'type': 'fakefur_strand', 'tangents': str(tmp_path / 'ok.npy'),
                      'kd': -1.0})


@pytest.mark.parametrize('bsdf', ['fakefur_strand', 'hair'])
def test_strand_scene_renders(strands, tmp_path, bsdf):
    """A furred sphere's strand scene, with fakefur's hair or Mitsuba's hair BSDF."""
    fur = {'type': 'fakefur', 'density': 2000.0, 'length': 0.1, 'radius_base': 0.002,
           'radius_tip': 0.001, 'hair_count': 0, 'tangent': [1, 1, 3], 'kd_skin': 0.8,
           'skin_color': {'type': 'rgb', 'value': [0.9, 0.5, 0.4]}}
    scene = {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 3},
             'sensor': {'type': 'perspective', 'fov': 30,
                        'to_world': mi.ScalarTransform4f().look_at(
                            origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                        'film': {'type': 'hdrfilm', 'width': 32, 'height': 32}},
             'ball': {'type': 'sphere', 'bsdf': fur},
             'sun': {'type': 'directional', 'direction': [1, 1, -1], 'irradiance': 2.0}}
    st = strands.grow(mi.load_dict({'type': 'sphere'}), 2000.0, 0.1, 0.002, 0.001,
                      tangent=(1, 1, 3))
    strands.write(st, tmp_path / 'c.txt', tmp_path / 't.npy')
    d = strands.strand_scene(scene, 'ball', tmp_path / 'c.txt', tmp_path / 't.npy', bsdf=bsdf)
    assert d['ball']['bsdf']['type'] == 'diffuse'
    assert np.allclose(d['ball']['bsdf']['reflectance']['value'], [0.72, 0.4, 0.32])
    img = np.array(mi.render(mi.load_dict(d), spp=8))
    assert np.all(np.isfinite(img)) and img.mean() > 0.01
    # the strands are there: the sphere with them differs from the bare skin
    bare = dict(d)
    bare.pop('ball_strands')
    assert np.abs(np.array(mi.render(mi.load_dict(bare), spp=8)) - img).mean() > 1e-3


def test_hair_sigma_a_inverts_colour(strands):
    """Chiang et al.'s fit: darker hair, more absorption; white hair, none."""
    s = strands.hair_sigma_a([1.0, 0.5, 0.1])
    assert s[0] < 1e-6 and s[1] < s[2]


def test_crossings_counts_every_strand_along_a_ray(variant_llvm_ad_rgb, tmp_path):
    """Three strands across the x axis at x = 0.2, 0.5, 0.8: a ray along it meets all
    three (one hair counted once although the ray enters and leaves it), a ray beside
    them none, a ray from between the first two the last two; past ``most`` it says so."""
    from fakefur_mi import strands as S
    path = tmp_path / 'c.txt'
    path.write_text(''.join(f'{x} -1 0 1e-3\n{x} 1 0 1e-3\n\n' for x in (0.2, 0.5, 0.8)))
    scene = mi.load_dict({'type': 'scene', 'c': {'type': 'linearcurve',
                                                 'filename': str(path)}})
    o = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.35, 0.0, 0.0]])
    d = np.tile([1.0, 0.0, 0.0], (3, 1))
    np.testing.assert_array_equal(measure.crossings(scene, o, d), [3, 0, 2])
    np.testing.assert_array_equal(measure.crossings(scene, o, d, most=3), [3, 0, 2])
    with pytest.raises(ValueError, match='more than 2 strands'):
        measure.crossings(scene, o, d, most=2)


@pytest.mark.parametrize('light, tol', [((10.0, 135.0), 0.04), ((40.0, 135.0), 0.02),
                                        ((45.0, 90.0), 0.02), ((10.0, 0.0), 0.02),
                                        ((10.0, 180.0), 0.02)],
                         ids=['near-view', 'off-plane', 'across', 'in-plane', 'in-plane-back'])
def test_the_first_hairs_light_matches_strands(strands, tmp_path, light, tol):
    """The shadow on the hair seen (the view straight down onto the patch, D A_h 8, hair
    45 degrees from the normal), as the coat states it (correlated_shadow: at its depth,
    the light's path through the view's hair-free strip), against the fraction of the
    hairs that strands grown from the coat show lit (measure.hair_visibility, the hit
    hair's own segment passed through): within ``tol``. Taken as independent (depth_shadow),
    the paths' model misses the lights in the plane of the hair and the view by 0.3-0.45,
    and the light 10 degrees from the view by 0.04 (docs/MODEL.md); Mitsuba's own shadow
    rays lose 13-17 % of the in-plane light to their own curve, and none elsewhere."""
    from fakefur_mi.model.core import correlated_shadow, depth_shadow, strip_width
    elev = math.radians(45.0)
    t = np.array([math.sin(elev), 0.0, math.cos(elev)])
    coat = measure.patch_coat(8.0, *FIG4_COAT, tangent=tuple(float(c) for c in t))
    curve, tangents = measure.grow_patch(mi, coat, str(tmp_path))
    scene = mi.load_dict(strands.strand_scene(measure.patch_scene(mi, coat, 0, 'sky', 2, 8),
                                              'skin', curve, tangents))
    th, ph = (math.radians(a) for a in light)
    l = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    spawned, lit = measure.hair_visibility(mi, scene, l)
    e = np.array([0.0, 0.0, 1.0])
    d_ah = coat['density'] * coat['length'] * (coat['radius_base'] + coat['radius_tip'])

    def x(v):
        return d_ah * np.linalg.norm(np.cross(v, t)) / v[2]
    ss = math.sqrt((1 - (t @ l) ** 2) * (1 - (t @ e) ** 2))
    kappa = (l @ e - (t @ l) * (t @ e)) / ss
    s_phi = abs(l @ np.cross(e, t)) / ss
    c = float(np.array(strip_width(mi.Float(coat['density']), coat['length'],
                                   coat['radius_base'], coat['radius_tip'], t[2]))[0])
    model = float(np.array(correlated_shadow(mi.Float(0.5), mi.Float(x(e)), mi.Float(x(l)),
                                             mi.Float(kappa), mi.Float(s_phi), mi.Float(c),
                                             0.0))[0])
    apart = float(np.array(depth_shadow(mi.Float(0.5), mi.Float(x(e)), mi.Float(x(l)),
                                        0.0))[0])
    assert abs(model - lit) <= tol, (model, lit, apart, spawned)
    if kappa > 0.9999:   # in the plane
        assert lit - apart > 0.25 and lit - spawned > 0.1, (lit, apart, spawned)
    else:
        assert abs(spawned - lit) < 0.01, (spawned, lit)
