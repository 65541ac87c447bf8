"""The fur layer past the skin (fakefur_mi.shells, the fakefur_shell BSDF).

What it must do (issue "A fuzzy outline and close-ups"): leave the interior as the
coat alone renders it, give rays that pass the skin the coverage that strands grown
from the same parameters give them, load from XML and Python with one option, and
stay differentiable.
"""

import dataclasses
import gc
import math
import re
import weakref

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import fakefur_mi
import measure
from fakefur_mi import shells
from fakefur_mi import strands as S
from fakefur_mi.plugins.fakefur_shell import STEEP
from fakefur_mi.model import core, curved as curved_model, layer
from fakefur_mi.params import FakeFurError
from fakefur_mi.scene import SceneError, load_scene

LENGTH, RB, RT, DENSITY = 0.08, 1e-4, 5e-5, 41700.0
TANGENT = (1.0, 1.0, 3.0)
T_Z = 3.0 / math.sqrt(11.0)
HEIGHT = LENGTH * T_Z


def coat(**extra):
    d = {'type': 'fakefur', 'density': DENSITY, 'length': LENGTH, 'radius_base': RB,
         'radius_tip': RT, 'hair_count': 0, 'tangent': list(TANGENT), 'shell': True,
         'multiple_scattering': False}
    d.update(extra)
    return d


def sphere_scene(bsdf, integrator='volpath', res=48):
    return {'type': 'scene', 'integrator': {'type': integrator, 'max_depth': 3},
            'sensor': {'type': 'perspective', 'fov': 30,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': res, 'height': res}},
            'ball': {'type': 'sphere', 'bsdf': bsdf},
            'key': {'type': 'directional', 'direction': [1, 1, -1], 'irradiance': 2.0},
            'ambient': {'type': 'constant', 'radiance': 0.3}}


def shell_of(scene):
    return next(s for s in scene.shapes() if s.id().endswith('_shell'))


def cow_scene(res):
    """sphere_scene with the cow mesh (creased, no UVs) for the sphere, combed, a short
    coat."""
    d = sphere_scene(coat(tangent=[0, 1, 0], tangent_space='comb', length=0.05), res=res)
    d['ball'] = {'type': 'obj', 'filename': 'tests/data/cow.obj', 'bsdf': d['ball']['bsdf']}
    return d


# -- building it -------------------------------------------------------------------

def test_the_option_grows_a_shell_at_the_hairs_height(variant_llvm_ad_rgb):
    scene = fakefur_mi.load_dict(sphere_scene(coat(), integrator='path'))
    ids = sorted(s.id() for s in scene.shapes())
    assert ids == ['ball', 'ball_shell']
    assert str(scene.integrator()).startswith('VolumetricSimplePathIntegrator')
    assert 'max_depth = 3' in str(scene.integrator())
    bbox = shell_of(scene).bbox()
    assert np.allclose(np.array(bbox.max), 1.0 + HEIGHT, rtol=1e-5)
    # without the option, the scene is Mitsuba's own
    plain = fakefur_mi.load_dict(sphere_scene(coat(shell=False), integrator='path'))
    assert [s.id() for s in plain.shapes()] == ['ball']
    assert str(plain.integrator()).startswith('PathIntegrator')


def test_mesh_shell_offsets_each_vertex_by_its_height(variant_llvm_ad_rgb):
    """On a mesh the shell is the skin moved along its normals by l max(T.N, z_min),
    T the coat's own tangent at each vertex; the attributes travel with it."""
    mesh = mi.load_dict({'type': 'obj', 'filename': 'tests/data/cow.obj'})
    params = mi.traverse(mesh)
    v = np.array(params['vertex_positions']).reshape(-1, 3)
    n = np.array(params['vertex_normals']).reshape(-1, 3)
    hair = np.tile(np.array([0.0, 1.0, 0.0], np.float32), len(v))
    mesh.add_attribute('vertex_hair', 3, hair)
    bsdf = mi.load_dict(coat(tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'},
                             tangent_space='world', length=0.05))
    shell = shells.mesh_shell(mi, mesh, bsdf)('cow_shell')
    sv = np.array(mi.traverse(shell)['vertex_positions']).reshape(-1, 3)
    h = np.linalg.norm(sv - v, axis=1)
    # T = +y world: T.N = n_y where the hair points out of the skin, else the minimum
    expect = 0.05 * np.maximum(n[:, 1], core.LAYER_TZ_MIN)
    assert np.allclose(h, expect, rtol=1e-3, atol=1e-6)
    assert np.allclose(np.array(mi.traverse(shell)['vertex_hair']), hair)
    spread = np.array(mi.traverse(shell)[shells.SPREAD])
    assert np.all(spread > 0.5) and np.all(np.isfinite(spread))


def test_a_mesh_gets_its_layer_in_a_scene(variant_llvm_ad_rgb):
    """End to end on a third-party mesh (combed, no UVs): the shell mesh carries the
    fakefur_shell BSDF and S, and the scene renders."""
    scene = fakefur_mi.load_dict(cow_scene(16))
    shell = shell_of(scene)
    assert shell.is_mesh() and str(shell.bsdf()).startswith('FakeFurShell')
    assert shell.has_attribute(shells.SPREAD)
    img = np.array(mi.render(scene, spp=2))
    assert np.all(np.isfinite(img)) and img.max() > 0


@pytest.mark.parametrize('bad, message', [
    ({'hair_area': 0.15, 'length': None}, 'needs the hair length'),
])
def test_the_layer_needs_the_hair_length(variant_llvm_ad_rgb, bad, message):
    b = coat()
    for k in ('length', 'radius_base', 'radius_tip'):
        b.pop(k)
    b['hair_area'] = 0.15
    with pytest.raises(FakeFurError, match=message):
        fakefur_mi.load_dict(sphere_scene(b))


def test_an_integrator_without_null_transmission_is_refused(variant_llvm_ad_rgb):
    d = sphere_scene(coat())
    d['integrator'] = {'type': 'direct'}
    with pytest.raises(FakeFurError, match='needs an integrator that takes null'):
        fakefur_mi.load_dict(d)


def test_a_varying_height_on_a_sphere_is_refused(variant_llvm_ad_rgb):
    tex = mi.TensorXf(np.array([[[1, 0, 0.2], [0, 0, 1]]], np.float32))
    b = coat(tangent={'type': 'bitmap', 'data': tex, 'raw': True})
    with pytest.raises(FakeFurError, match='needs one hair height everywhere'):
        fakefur_mi.load_dict(sphere_scene(b))


# -- (a) the interior is the coat's own ------------------------------------------

def test_rays_that_reach_the_skin_see_exactly_the_coat(variant_llvm_ad_rgb):
    """eval, pdf and sample of the shell, for rays that go on to the skin, are the
    coat's at the point where they reach it (directions carried between the frames)."""
    scene = fakefur_mi.load_dict(sphere_scene(coat(multiple_scattering=True)))
    n = 4096
    rng = np.random.default_rng(0)
    r = np.sqrt(rng.random(n)) * 0.999
    phi = rng.random(n) * 2 * np.pi
    o = np.stack([r * np.cos(phi), np.full(n, -5.0), r * np.sin(phi)], 1)
    check_the_shell_is_the_coat(scene, 'ball', o, [0, 1, 0], rng)


def check_the_shell_is_the_coat(scene, skin_id, origins, direction, rng):
    """The shell's eval, pdf, sample and null transmission for rays from ``origins``
    along ``direction``, all of which reach the skin, against the coat's where they
    reach it."""
    skin = next(s for s in scene.shapes() if s.id() == skin_id)
    skin_only = mi.load_dict({'type': 'scene', skin_id: skin})
    n = len(origins)
    ray = mi.Ray3f(mi.Point3f(origins.astype(np.float32).T), mi.Vector3f(direction))
    si = scene.ray_intersect(ray)
    assert np.all(np.array(si.shape == mi.ShapePtr(shell_of(scene))))
    sk = skin_only.ray_intersect(ray)
    shell_bsdf, coat_bsdf = shell_of(scene).bsdf(), sk.bsdf()
    ctx = mi.BSDFContext()
    wo = dr.normalize(mi.Vector3f(rng.normal(size=(3, n)).astype(np.float32)))
    wo = dr.select(dr.dot(wo, sk.n) < 0, -wo, wo)
    a = shell_bsdf.eval(ctx, si, si.to_local(wo))
    b = coat_bsdf.eval(ctx, sk, sk.to_local(wo))
    assert np.allclose(np.array(a), np.array(b), rtol=2e-4, atol=1e-6)
    pa = shell_bsdf.pdf(ctx, si, si.to_local(wo))
    pb = coat_bsdf.pdf(ctx, sk, sk.to_local(wo))
    assert np.allclose(np.array(pa), np.array(pb), rtol=2e-4, atol=1e-6)
    u1, u2 = mi.Float(rng.random(n)), mi.Point2f(rng.random((2, n)))
    bsa, wa = shell_bsdf.sample(ctx, si, u1, u2)
    bsb, wb = coat_bsdf.sample(ctx, sk, u1, u2)
    assert np.allclose(np.array(wa), np.array(wb), rtol=2e-4, atol=1e-6)
    assert np.allclose(np.array(si.to_world(bsa.wo)), np.array(sk.to_world(bsb.wo)),
                       atol=1e-4)
    assert np.array_equal(np.array(bsa.sampled_type), np.array(bsb.sampled_type))
    assert np.allclose(np.array(shell_bsdf.eval_null_transmission(si)), 0.0)


def test_the_layer_grows_over_mitsubas_rectangle(variant_llvm_ad_rgb):
    """Mitsuba's rectangle is a mesh whose ``traverse`` hands out only its transform:
    its shell is read from the mesh's own buffers, its four corners raised by h along
    the normal, and rays that reach it see exactly the coat."""
    to_world = (mi.ScalarTransform4f().translate([0.2, 0.0, 0.1])
                .rotate([1, 0, 0], 90.0).scale([0.8, 0.6, 1.0]))
    d = sphere_scene(coat(multiple_scattering=True))
    d['ball'] = {'type': 'rectangle', 'to_world': to_world, 'bsdf': d['ball']['bsdf']}
    scene = fakefur_mi.load_dict(d)
    skin = next(s for s in scene.shapes() if s.id() == 'ball')
    corners = np.array([[x, y, 0.0] for x, y in ((-1, -1), (1, -1), (-1, 1), (1, 1))])
    m = np.array(to_world.matrix, np.float64)
    world = corners @ m[:3, :3].T + m[:3, 3]
    normal = m[:3, :3] @ [0.0, 0.0, 1.0]
    normal /= np.linalg.norm(normal)
    shell = np.array(shell_of(scene).vertex_positions_buffer()).reshape(-1, 3)
    skin_v = np.array(skin.vertex_positions_buffer()).reshape(-1, 3)
    order = [int(np.argmin(np.linalg.norm(skin_v - w, axis=1))) for w in world]
    assert np.allclose(skin_v[order], world, atol=1e-5)
    assert np.allclose(shell[order], world + HEIGHT * normal, atol=1e-5)
    # rays down the normal onto the skin, from in front of the shell
    rng = np.random.default_rng(1)
    u = rng.uniform(-0.95, 0.95, (2048, 2))
    on = np.c_[u, np.zeros(len(u))] @ m[:3, :3].T + m[:3, 3]
    down = [float(c) for c in -normal]
    check_the_shell_is_the_coat(scene, 'ball', on + 2.0 * normal, down, rng)


def _chord_against_trace(kind, n=100000):
    """Rays at random directions onto the shell over ``kind`` (a sphere, or the cow mesh
    with a short coat): the shell's chord (the skin's face under the shell's, traced
    where that misses) and, for the same rays, a trace against the skin and the layer's
    copy and one against the skin alone."""
    scene = fakefur_mi.load_dict(cow_scene(16) if kind == 'mesh' else
                                 sphere_scene(coat(tangent_space='local'), res=16))
    shell = shell_of(scene)
    bsdf = shell.bsdf()
    rng = np.random.default_rng(1)
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1)[:, None]
    target = np.array(shell.sample_position(0.0, mi.Point2f(rng.random((2, n)))).p).T
    size = float(np.linalg.norm(np.array(scene.bbox().extents())))
    ray = mi.Ray3f(mi.Point3f((target - w * size).astype(np.float32).T),
                   mi.Vector3f(w.astype(np.float32).T))
    si = scene.ray_intersect(ray)
    on = si.is_valid() & (si.shape == mi.ShapePtr(shell))
    hit, on_skin, _, d_ = bsdf._chord(si, on)
    entering = on & (dr.dot(si.n, d_) < 0.0)
    follow = bsdf.follow(si)
    ref = bsdf.inner_scene.ray_intersect(follow, entering)
    alone = mi.load_dict({'type': 'scene', 'skin': bsdf.skin}).ray_intersect(follow, entering)
    a = lambda x: np.array(x)
    return dict(on=a(entering), on_skin=a(on_skin), prim=a(hit.prim_index), t=a(hit.t),
                ref_skin=a(ref.is_valid() & (ref.shape == mi.ShapePtr(bsdf.skin))), ref_t=a(ref.t),
                alone_prim=a(alone.prim_index), alone_t=a(alone.t),
                cos=np.abs(a(dr.dot(si.n, d_))))


@pytest.mark.parametrize('kind', ['sphere', 'mesh'])
def test_the_skin_found_under_the_shell_is_the_traced_one(variant_llvm_ad_rgb, kind):
    """The shell looks for the skin first on the skin's primitive under its own (on a
    mesh the face of the same index, a mesh's shell has the skin's faces, and a walk
    from it across the neighbours toward the ray) and traces only the rays that miss
    it. Against a trace of every ray: on a sphere the same rays reach the skin, at the
    same point; on a mesh with creases (the cow, a long coat) they agree but where the
    offset layer folds over itself in a crease (the trace ends at the fold, before the
    skin; the ray is steep and does reach the skin), and the point is the skin's first
    but where a crease's neighbouring face comes first (in a fold too)."""
    r = _chord_against_trace(kind)
    on = r['on']
    assert on.sum() > 0.9 * len(on)
    differ = on & (r['on_skin'] != r['ref_skin'])
    both = on & r['on_skin'] & r['ref_skin']
    assert both.sum() > 0.3 * on.sum() and (on & ~r['ref_skin']).sum() > 0.05 * on.sum()
    if kind == 'sphere':
        assert differ.sum() == 0
        assert np.array_equal(r['prim'][both], r['alone_prim'][both])
        assert np.allclose(r['t'][both], r['alone_t'][both], rtol=1e-5, atol=1e-7)
        return
    # how many fold rays the walk takes on to the skin grows with its reach (WALK
    # faces): 0.37 % of the rays at 3 faces, 0.54 % at 8
    assert differ.sum() < 1e-2 * on.sum()
    # each one a fold: the shell says skin, the trace met the layer first, steeply...
    assert np.all(r['on_skin'][differ])
    assert np.all(r['ref_t'][differ] < r['alone_t'][differ])
    assert np.all(r['cos'][differ] > STEEP)
    # ... and the walk's point is where the ray meets the skin (the skin's own first
    # hit, or, in a crease, a face just beyond it)
    fold_same = r['prim'][differ] == r['alone_prim'][differ]
    assert fold_same.mean() > 0.85
    assert np.allclose(r['t'][differ][fold_same], r['alone_t'][differ][fold_same],
                       rtol=1e-4, atol=1e-6)
    assert np.all(r['t'][differ][~fold_same] >= r['alone_t'][differ][~fold_same])
    same = r['prim'][both] == r['alone_prim'][both]
    assert same.mean() > 0.999
    assert np.allclose(r['t'][both][same], r['alone_t'][both][same], rtol=1e-4, atol=1e-6)
    # where a crease's neighbouring face comes first, it does so just before
    assert np.all(r['t'][both][~same] >= r['alone_t'][both][~same])


def test_the_interior_renders_as_the_coat_alone(variant_llvm_ad_rgb):
    """Away from the outline, the render with the layer equals the coat's (its own
    render, path integrator) within the Monte Carlo error of the two."""
    res = 48
    base = mi.load_dict(sphere_scene(coat(shell=False, multiple_scattering=True),
                                     integrator='path', res=res))
    with_layer = fakefur_mi.load_dict(sphere_scene(coat(multiple_scattering=True), res=res))
    runs = {}
    for name, sc in (('base', base), ('layer', with_layer)):
        imgs = [np.array(mi.render(sc, spp=16, seed=10 * k + (name == 'layer')))[..., :3]
                for k in range(8)]
        runs[name] = np.array(imgs)
    ys, xs = np.mgrid[0:res, 0:res]
    # pixels well inside the outline (the skin's outline is at 0.85 of the frame's
    # half-width, the layer's at 0.915)
    rad = np.hypot(xs + 0.5 - res / 2, ys + 0.5 - res / 2) / (res / 2)
    inner = rad < 0.7
    a = runs['base'][:, inner].mean(axis=(1, 2))
    b = runs['layer'][:, inner].mean(axis=(1, 2))
    diff = a.mean() - b.mean()
    err = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    assert abs(diff) < 4 * err + 1e-7, (diff, err)
    # and the outline does change: hair appears past the skin
    ring = (rad > 0.86) & (rad < 0.91)
    assert np.abs(runs['base'][:, ring].mean() - runs['layer'][:, ring].mean()) > 0.02


def test_the_layer_keeps_the_coats_colour_in_a_spectral_variant():
    """In llvm_ad_spectral the layer's continuation ray keeps the interaction's
    wavelengths, so the coat past the shell is evaluated at them: the mean chromaticity
    over the sphere with the layer equals the coat's own (path integrator), as in RGB.
    Its ray built without them turned the coat grey (r 0.34 against 0.42 here)."""
    from conftest import set_variant_or_skip
    set_variant_or_skip('llvm_ad_spectral')
    tan = {'type': 'rgb', 'value': [0.6, 0.35, 0.15]}
    chroma = {}
    for name, shell in (('coat', False), ('layer', True)):
        d = sphere_scene(coat(shell=shell, hair_color=tan), res=32,
                         integrator='volpath' if shell else 'path')
        scene = (fakefur_mi.load_dict if shell else mi.load_dict)(d)
        img = np.array(mi.render(scene, spp=64, seed=3))[..., :3].reshape(-1, 3)
        seen = img.sum(1) > 1e-4
        chroma[name] = (img[seen] / img[seen].sum(1, keepdims=True)).mean(0)
    assert chroma['coat'][0] > 0.4, chroma   # a tan coat, not grey (1/3)
    assert np.abs(chroma['layer'] - chroma['coat']).max() < 0.02, chroma


# -- (b) the coverage at the outline, against strands ------------------------------

def strands_over(shape, length, tangent, tmp_path):
    """(scene of the skin with straight strands grown over it at the coat's density and
    radii, scene of the skin alone) for the coverage tests."""
    st = S.grow(mi.load_dict(shape), DENSITY, length, RB, RT, tangent=tangent, seed=3)
    S.write(st, tmp_path / 'c.txt', tmp_path / 't.npy')
    strands = mi.load_dict({'type': 'scene', 'skin': shape,
                            'hair': {'type': 'linearcurve', 'filename': str(tmp_path / 'c.txt')}})
    return strands, mi.load_dict({'type': 'scene', 'skin': shape})


@pytest.mark.parametrize('kind', ['sphere', 'cylinder'])
def test_outline_coverage_matches_strands(variant_llvm_ad_rgb, tmp_path, kind):
    """The probability that a ray passing the skin at distance d meets a hair, as a
    function of d/h: the layer against straight strands grown from the same
    parameters (same density, length, taper, direction), within 3 standard errors of
    the strand measurement, over 0 <= d <= 0.95 h (above that the strands' tips rise
    l^2 (1 - T_z^2) / 2R, 0.8 % of h, above the layer: their rounded skin)."""
    if kind == 'sphere':
        shape = {'type': 'sphere', 'radius': 1.0}
        radius = 1.0
    else:
        shape = {'type': 'cylinder', 'p0': [0, 0, -1.5], 'p1': [0, 0, 1.5], 'radius': 0.6}
        radius = 0.6
    strands, skin_scene = strands_over(shape, LENGTH, TANGENT, tmp_path)
    scene = fakefur_mi.load_dict({'type': 'scene', 'integrator': {'type': 'volpath'},
                                  'skin': dict(shape, bsdf=coat())})
    rng = np.random.default_rng(1)
    d = rng.uniform(0.0, 0.95 * HEIGHT, 1_000_000)
    o, sectors = measure.outline_rays(kind, radius, d, rng)
    hit = measure.strand_hits(mi, strands, skin_scene, o).astype(np.float64)
    alpha = measure.layer_opacity(mi, shell_of(scene), o)
    edges = np.linspace(0.0, 0.95 * HEIGHT, 20)
    s_mean, s_err = measure.binned(d, hit, sectors, edges)
    l_mean, _ = measure.binned(d, alpha, sectors, edges)
    assert np.all(np.abs(s_mean - l_mean) <= 3 * s_err), np.c_[s_mean, s_err, l_mean]
    # not trivially: the coverage falls from nearly 1 to about a half across the layer
    assert s_mean[0] > 0.95 and s_mean[-1] < 0.75


def test_over_curved_skin_the_layer_is_as_high_as_the_hairs_climb(variant_llvm_ad_rgb,
                                                                    tmp_path):
    """Long hair lying low on a sphere (l = 0.25, T_z = 0.29) climbs away from the skin:
    its tips stand 37 % above l T_z. A ``curved`` coat's layer is that high and its
    chord meets the hairs as they stand there (steeper with height): its coverage past
    the outline against strands, within 3 standard errors over 0 <= d <= 0.95 of its
    height; the flat layer ends at l T_z, where the strands still cover a third."""
    length, tangent = 0.25, (1.0, 0.0, 0.3)
    shape = {'type': 'sphere', 'radius': 1.0}
    strands, skin_scene = strands_over(shape, length, tangent, tmp_path)
    shells = {}
    for curved in (True, False):
        scene = fakefur_mi.load_dict({'type': 'scene', 'integrator': {'type': 'volpath'},
                                      'skin': dict(shape, bsdf=coat(
                                          length=length, tangent=list(tangent),
                                          curved=curved))})
        shells[curved] = shell_of(scene)
    t_z = 0.3 / math.hypot(1.0, 0.3)
    flat_h = length * t_z
    top = float(np.array(shells[True].bbox().max)[0]) - 1.0
    want = layer.layer_top(mi.Float(length), mi.Float(t_z), mi.Float(1.0))
    assert top == pytest.approx(float(want[0]), rel=1e-4)
    assert top > 1.3 * flat_h
    rng = np.random.default_rng(1)
    d = rng.uniform(0.0, 0.95 * top, 1_000_000)
    o, sectors = measure.outline_rays('sphere', 1.0, d, rng)
    hit = measure.strand_hits(mi, strands, skin_scene, o).astype(np.float64)
    edges = np.linspace(0.0, 0.95 * top, 20)
    s_mean, s_err = measure.binned(d, hit, sectors, edges)
    l_mean, _ = measure.binned(d, measure.layer_opacity(mi, shells[True], o), sectors, edges)
    assert np.all(np.abs(s_mean - l_mean) <= 3 * s_err), np.c_[s_mean, s_err, l_mean]
    f_mean, _ = measure.binned(d, measure.layer_opacity(mi, shells[False], o), sectors, edges)
    above = edges[:-1] > 1.05 * flat_h
    assert np.all(f_mean[above] == 0.0) and s_mean[above].max() > 0.3


SKINS = {'sphere': ({'type': 'sphere', 'radius': 1.0}, 1.0),
         'cylinder': ({'type': 'cylinder', 'p0': [0, 0, -1.5], 'p1': [0, 0, 1.5],
                       'radius': 0.6}, 0.6)}


@pytest.mark.parametrize('kind', ['sphere', 'cylinder'])
def test_the_layers_shadow_matches_strands(variant_llvm_ad_rgb, tmp_path, kind):
    """The shadow of the hair that a chord meets: from points in the layer (at 0.5 and
    0.85 of its height) along L, the probability that the straight line passes the
    strands against the layer's transmittance (layer.layer_shadow), binned by L.N.

    - Where the line meets the skin the layer gives no light, and it gives some where
      the line passes the skin (on the sphere exactly, but for lines that graze it; on
      the cylinder the normal section along L is an ellipse, which falls away faster
      than the shadow's circle of its curvature: under 1 % of the lines that pass).
    - Optical depth (-ln of the pass fraction, where it is between 0.05 and 0.95) within
      8 % of the strands'. Measured: within 3.5 % at half the height, up to 5.5 % at
      0.85 (seeds 6-9), the layer the more opaque: along short paths its extinction is
      2-4 % above the strands' over its upper half (1 % below), a bias that the
      coverage tests show too (+1 to +2 standard errors). Flat skin with vertical hair,
      where the layer's extinction 2 D r(z) is exact, shows it as well (Mitsuba's
      strands 3-4 % short of it at 0.75-0.95 of the height, 1-2 % untapered): the
      strands' placement and their tapered tips, most likely, rather than the layer.
    - Over the sphere's middle (|z| <= 0.5): its frame (dp/du, dp/dv) twists towards
      the poles, which the shadow's roots, carried rigidly along L, leave out.
    - Not trivially: just below the horizon the strands pass more than a tenth of the
      lines, where f_surf gave the layer's hair no light at all."""
    shape, radius = SKINS[kind]
    strands, skin_scene = strands_over(shape, LENGTH, TANGENT, tmp_path)
    shell = shell_of(fakefur_mi.load_dict({'type': 'scene', 'integrator': {'type': 'volpath'},
                                           'skin': dict(shape, bsdf=coat(curved=True))}))
    top = float(np.array(shell.bbox().max)[0]) - radius
    rng = np.random.default_rng(6)
    n = 500_000
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    sector = (phi / (2.0 * np.pi) * 32).astype(int)
    if kind == 'sphere':
        z = rng.uniform(-0.5, 0.5, n)
        u = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], 1)
        root = u * radius
    else:
        u = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], 1)
        root = u * radius + np.stack([np.zeros(n), np.zeros(n), rng.uniform(-1, 1, n)], 1)
    si = skin_scene.ray_intersect(mi.Ray3f(mi.Point3f((root + u).astype(np.float32).T),
                                           mi.Vector3f((-u).astype(np.float32).T)))
    bsdf = shell.bsdf()
    p = bsdf.coat.fur_params(si, True)
    frac = rng.choice([0.5, 0.85], n)
    hair = dataclasses.replace(bsdf._end(si, p, True),
                               z=mi.Float((frac * top).astype(np.float32)))
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    l = mi.Vector3f(w.astype(np.float32).T)
    kappa_l = dr.maximum(curved_model.normal_curvature(si.to_local(l), p.curvature), 0.0)
    shadow = np.array(layer.layer_shadow(l, hair, kappa_l, p.hair_count))
    line = mi.Ray3f(mi.Point3f((root + u * (frac * top)[:, None]).astype(np.float32).T), l)
    passed = ~np.isfinite(np.array(strands.ray_intersect(line).t))
    on_skin = np.isfinite(np.array(skin_scene.ray_intersect(line).t))
    # where the line meets the skin, no light (but for lines that graze it: float32)
    assert (shadow[on_skin] > 0.0).mean() < 1e-4
    assert (shadow[~on_skin] == 0.0).mean() < (1e-4 if kind == 'sphere' else 0.01)
    mu = (w * u).sum(1)
    edges = np.array([-0.6, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.4, 0.7, 1.0])
    for f in (0.5, 0.85):
        m = frac == f
        s_mean, s_err = measure.binned(mu[m], passed[m].astype(np.float64), sector[m], edges)
        l_mean, _ = measure.binned(mu[m], shadow[m], sector[m], edges)
        # optical depths, where the pass fraction is neither ~0 nor ~1
        ok = (s_mean > 0.05) & (s_mean < 0.95)
        ratio = np.log(l_mean[ok]) / np.log(s_mean[ok])
        assert np.all(np.abs(ratio - 1.0) < 0.08), np.c_[edges[:-1], s_mean, s_err, l_mean]
        # not trivially: just below the horizon the strands let over a tenth of the
        # light by (f_surf gave the layer's hair none there)
        assert s_mean[3] > 0.1


def test_the_rim_is_as_bright_as_strands(variant_llvm_ad_rgb, tmp_path):
    """The layer's rim as a picture: single scattering, the sphere lit by the key from
    behind and the sky, 128 px (the layer about 5 px high): mean luminance past the
    skin's outline, by the pixel's distance from it (0-1.5, 1.5-3, 3-6 px), within 4 %
    of the strands' grown from the same parameters (256 spp each). Measured: 0.995,
    0.972 and 0.994 of the strands' (0.971-0.975 at 1.5-3 px over three seeds of
    both renders), the coat itself 0.975 inside the outline. With f_surf for the
    layer's own shadow (until 2026-12-15) the rim was 12 % too dark at 1.5-3 px."""
    from scipy.ndimage import distance_transform_edt
    d = sphere_scene(coat(curved=True), res=128)
    d['integrator']['max_depth'] = 2  # single scattering, as the coat
    d['key']['direction'] = [1, -1, -1]  # from behind the sphere, upper left
    st = S.grow(mi.load_dict({'type': 'sphere'}), DENSITY, LENGTH, RB, RT, tangent=TANGENT,
                seed=0)
    S.write(st, tmp_path / 'c.txt', tmp_path / 't.npy')
    strands = mi.load_dict(S.strand_scene(d, 'ball', str(tmp_path / 'c.txt'),
                                          str(tmp_path / 't.npy')))
    lum = np.array([0.2126, 0.7152, 0.0722])
    ref = np.array(mi.render(strands, spp=256, seed=1))[..., :3] @ lum
    img = np.array(mi.render(fakefur_mi.load_dict(d), spp=256, seed=4))[..., :3] @ lum
    sensor = mi.load_dict(d['sensor'])
    w, h = mi.traverse(sensor)['film.size']
    ys, xs = np.mgrid[0:h, 0:w]
    uv = mi.Point2f(((xs.ravel() + 0.5) / w).astype(np.float32),
                    ((ys.ravel() + 0.5) / h).astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5, 0.5))
    bare = mi.load_dict({'type': 'scene', 's': {'type': 'sphere'}})
    skin = np.array(bare.ray_intersect(ray).is_valid()).reshape(h, w)  # the pixels' centres
    out = distance_transform_edt(~skin)
    for a, b in ((0.0, 1.5), (1.5, 3.0), (3.0, 6.0)):
        m = ~skin & (out > a) & (out <= b)
        assert m.sum() > 300
        assert img[m].mean() / ref[m].mean() == pytest.approx(1.0, abs=0.04), (a, b)


def layer_furnace(density_area, multiple_scattering, res=128):
    """A sphere under a non-absorbing coat with the layer (hairs 0.1 long, T = (1, 0, 1),
    curved skin) in a white environment, volpath to depth 64: (image, the distance of
    each pixel's ray from the sphere's centre, the layer's height)."""
    length, rb, rt = 0.1, 2e-3, 1e-3
    bsdf = {'type': 'fakefur', 'hair_color': 1.0, 'skin_color': 1.0, 'specular_color': 1.0,
            'kd_skin': 1.0, 'kd': 0.5, 'ks': 0.5, 'density': density_area / (length * (rb + rt)),
            'length': length, 'radius_base': rb, 'radius_tip': rt, 'tangent': [1.0, 0.0, 1.0],
            'multiple_scattering': multiple_scattering, 'shell': True, 'curved': True}
    d = sphere_scene(bsdf, res=res)
    d['integrator']['max_depth'] = 64
    d.pop('key')
    d['ambient'] = {'type': 'constant', 'radiance': 1.0}
    img = np.array(mi.render(fakefur_mi.load_dict(d), spp=256, seed=3))[..., :3].mean(axis=2)
    ys, xs = np.mgrid[0:res, 0:res]
    f = 0.5 * res / math.tan(math.radians(15.0))
    ray = np.stack([(xs + 0.5 - res / 2) / f, np.ones((res, res)), (ys + 0.5 - res / 2) / f], -1)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    o = np.array([0.0, -4.5, 0.0])
    closest = np.linalg.norm(o + (-(ray @ o))[..., None] * ray, axis=-1)
    top = float(layer.layer_top(length, math.sqrt(0.5), 1.0))
    return img, closest, top


@pytest.mark.parametrize('density_area', [0.5, 3.0])
def test_a_non_absorbing_layer_returns_all_light_in_a_white_furnace(variant_llvm_ad_rgb,
                                                                    density_area):
    """The energy issue's furnace for the layer's rim: rays that pass the skin inside the
    layer of a coat that absorbs nothing return all the light, as the coat's own
    interior does, where the coat has multiple scattering (the layer's hair then gets
    the light that its single scattering loses to the layer's shadow and the skin:
    layer.layer_lost). By distance past the skin's outline, in quarters of the layer's
    height: within 4 % of 1 (measured 0.999-1.027; without it 0.22-0.74, the rim a dark
    line round a bright coat; the coat inside 1.003 and 1.033). Goldman's single
    scattering keeps losing it (0.26-0.84)."""
    img, closest, top = layer_furnace(density_area, True)
    # the coat inside the outline (its own multiple scattering: 0.986-1.036 in its tests)
    assert img[closest < 0.95].mean() == pytest.approx(1.0, abs=0.04)
    for a in (0.0, 0.25, 0.5, 0.75):
        m = (closest > 1.0 + a * top) & (closest < 1.0 + (a + 0.25) * top)
        assert m.sum() > 100
        assert img[m].mean() == pytest.approx(1.0, abs=0.04), a
    single, _, _ = layer_furnace(density_area, False)
    m = (closest > 1.0) & (closest < 1.0 + 0.5 * top)
    assert single[m].mean() < 0.9


def test_the_layers_lost_light_is_its_integral(variant_llvm_ad_rgb):
    check_layer_lost()


def test_the_layers_lost_light_in_a_scalar_variant(variant_scalar_rgb):
    check_layer_lost()


def check_layer_lost():
    """layer.layer_lost against the integral it approximates, by a 400 x 800 midpoint
    grid over the sphere in float64 (numpy): from a hair at the height fraction z over
    flat skin, 1 - int_up |T x L| e^(-x(z) |T x L| / L.z) dL / int |T x L| dL, with x(z)
    the tapered hairs' coverage above z: within 0.005 (the 18-direction rule; measured
    0.0022 at most over 4 coats and 3 heights)."""
    th = (np.arange(400) + 0.5) / 400 * np.pi
    ph = (np.arange(800) + 0.5) / 800 * 2 * np.pi
    th, ph = np.meshgrid(th, ph, indexing='ij')
    dw = np.sin(th) * (np.pi / 400) * (2 * np.pi / 800)
    L = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    rb, rt, length = 2e-3, 1e-3, 0.1
    for t, x_all in (((1.0, 0.0, 1.0), 0.5), ((1.0, 0.0, 1.0), 3.0), ((0.3, 1.0, 0.2), 1.0),
                     ((0.0, 0.1, 1.0), 0.3)):
        t = np.array(t) / np.linalg.norm(t)
        tv = mi.Vector3f(*[float(c) for c in t])
        s_tl = np.linalg.norm(np.cross(L, t), axis=-1)
        h = length * max(t[2], core.LAYER_TZ_MIN)
        for z in (0.05, 0.4, 0.9):
            above = (rb * (1 - z) + 0.5 * (rt - rb) * (1 - z * z)) / (0.5 * (rb + rt))
            up = L[..., 2] > 0
            trans = np.exp(-x_all * above * s_tl[up] / L[..., 2][up])
            want = 1.0 - (s_tl[up] * trans * dw[up]).sum() / (s_tl * dw).sum()
            hair = layer.LayerEnd(
                n=mi.Vector3f(0, 0, 1), t=tv, z=mi.Float(z * h), top=mi.Float(h),
                density=mi.Float(x_all / (length * (rb + rt))),
                hair_area=mi.Float(length * (rb + rt)), length=mi.Float(length),
                radius_base=mi.Float(rb), radius_tip=mi.Float(rt), spread=mi.Float(1.0),
                kappa_t=mi.Float(0.0))
            got = layer.layer_lost(tv, [(1.0, hair)], mi.Float(0.0))
            assert float(np.ravel(got)[0]) == pytest.approx(want, abs=0.005), (t, x_all, z)


def test_chord_counts_the_hair_fields_divergence(variant_llvm_ad_rgb):
    """A chord along the top of a flat layer meets the hairs at their tips, l along them:
    with the hair field's divergence delta its optical depth is max(1 - delta l, 0) of
    the one without (docs/MODEL.md, "The hair field's divergence"); the hair it meets
    carries delta on to its shadow."""
    t = mi.Vector3f(0.8, 0.3, 0.3)
    t = t / dr.norm(t)

    def end(delta):  # both ends alike: the chord runs along the flat layer's top
        return layer.LayerEnd(
            t=t, n=mi.Vector3f(0, 0, 1), density=mi.Float(3000.0),
            hair_area=mi.Float(0.3 * 6e-4), length=mi.Float(0.3), radius_base=mi.Float(4e-4),
            radius_tip=mi.Float(2e-4), spread=mi.Float(1.0), kappa_t=mi.Float(0.0),
            divergence=None if delta is None else mi.Float(delta))
    d = mi.Vector3f(0.6, -0.8, 0.0)
    tau0, _ = layer.layer_chord(d, end(None), end(None), mi.Float(0.5))
    for delta in (0.5, -0.4, 5.0):
        tau, hairs = layer.layer_chord(d, end(delta), end(delta), mi.Float(0.5))
        want = max(1.0 - delta * 0.3, 0.0)
        assert float(tau[0]) == pytest.approx(want * float(tau0[0]), rel=1e-5, abs=1e-9), delta
        assert all(float(h.divergence[0]) == pytest.approx(delta) for _, h in hairs)


def test_coverage_of_a_flat_chord_is_goldmans(variant_llvm_ad_rgb):
    """Crossing the layer from top to skin, sigma h / w.z is Goldman's x(w)."""
    rng = np.random.default_rng(2)
    w = rng.normal(size=(3, 64))
    w[2] = np.abs(w[2]) + 0.05
    w /= np.linalg.norm(w, axis=0)
    t = np.array(TANGENT) / np.linalg.norm(TANGENT)
    wv = mi.Vector3f(w.astype(np.float32))
    tv = mi.Vector3f(*[float(c) for c in t])
    sigma = layer.layer_extinction(wv, tv, 2.0, 0.15, 0.3)
    x = core.coverage(wv, tv, 2.0, 0.15)
    h = 0.3 * t[2]
    assert np.allclose(np.array(sigma) * h / w[2], np.array(x), rtol=1e-5)


# -- the hair met in the layer: sampling agrees with eval and pdf ------------------

def test_hair_events_sample_as_eval_and_pdf_say(variant_llvm_ad_rgb):
    scene = fakefur_mi.load_dict(sphere_scene(coat(multiple_scattering=True)))
    shell = shell_of(scene)
    n = 20000
    rng = np.random.default_rng(4)
    d = rng.uniform(0.05, 0.9, n) * HEIGHT
    o, _ = measure.outline_rays('sphere', 1.0, d, rng)
    ray = mi.Ray3f(mi.Point3f(o.astype(np.float32).T), mi.Vector3f(0, 1, 0))
    si = mi.load_dict({'type': 'scene', 's': shell}).ray_intersect(ray)
    bsdf = shell.bsdf()
    ctx = mi.BSDFContext()
    alpha = 1.0 - np.array(bsdf.eval_null_transmission(si))[0]
    u1, u2 = mi.Float(rng.random(n)), mi.Point2f(rng.random((2, n)))
    bs, w = bsdf.sample(ctx, si, u1, u2)
    null = np.array(bs.sampled_type) == int(mi.BSDFFlags.Null)
    # the null event with probability 1 - alpha, weight 1
    assert abs(null.mean() - (1 - alpha).mean()) < 4 * math.sqrt(0.25 / n)
    assert np.allclose(np.array(w)[:, null], 1.0)
    f = np.array(bsdf.eval(ctx, si, bs.wo))
    pdf = np.array(bsdf.pdf(ctx, si, bs.wo))
    hair = ~null & (np.array(bs.pdf) > 0)
    assert hair.sum() > 1000
    assert np.allclose(np.array(bs.pdf)[hair], pdf[hair], rtol=1e-4)
    assert np.allclose(np.array(w)[:, hair], f[:, hair] / pdf[hair], rtol=1e-3, atol=1e-6)


# -- (c) from XML and Python scenes -----------------------------------------------

XML = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, -4.5, 0" target="0, 0, 0" up="0, 0, 1"/></transform>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/></film>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
    </sensor>
    <emitter type="constant"><float name="radiance" value="0.5"/></emitter>
    <shape type="sphere" id="ball">
        <bsdf type="fakefur">
            <float name="density" value="41700"/>
            <float name="length" value="0.08"/>
            <float name="radius_base" value="1e-4"/>
            <float name="radius_tip" value="5e-5"/>
            <boolean name="shell" value="true"/>
        </bsdf>
    </shape>
</scene>
"""


def test_a_change_of_the_layers_height_after_loading_is_warned_once(variant_llvm_ad_rgb,
                                                                    capfd):
    """The shell is grown when the scene loads: a later change of the length, through
    Mitsuba's traverse, leaves it where it was, and the coat says so once; a change that
    the layer follows (it reads the density at each ray) says nothing."""
    def logged():  # Mitsuba's log, on stdout in a Python process
        out = capfd.readouterr()
        return out.out + out.err

    scene = fakefur_mi.load_dict(sphere_scene(coat()))
    params = mi.traverse(scene)
    params['ball.bsdf.density.value'] = DENSITY / 2
    params.update()
    assert 'fur layer' not in logged()
    for length in (0.1, 0.12):
        params['ball.bsdf.length.value'] = length
        params.update()
    log = logged()
    assert log.count('"length" changed, but the fur layer ("shell") stays at the height') == 1
    assert 'WARN' in log
    # without the layer, nothing to say
    plain = mi.traverse(fakefur_mi.load_dict(sphere_scene(coat(shell=False))))
    plain['ball.bsdf.length.value'] = 0.1
    plain.update()
    assert 'fur layer' not in logged()


def test_the_fit_refuses_the_layers_height(variant_llvm_ad_rgb, tmp_path):
    """fakefur fit would move the length under a shell that stays: refused in one line
    that names the parameter and the shape."""
    from fakefur_mi.fit import FitError, FitOptions, fit
    path = tmp_path / 'ball.xml'
    path.write_text(XML)
    with pytest.raises(FitError, match=r'^"length" sets the height of the fur layer '
                       r'\("shell"\) of shape "ball"') as e:
        fit(str(path), np.zeros((32, 32, 3)), ['density', 'length'],
            FitOptions(iters=1, progress=False))
    assert '\n' not in str(e.value)


def test_xml_and_python_scenes_get_the_layer(variant_llvm_ad_rgb, tmp_path):
    path = tmp_path / 'ball.xml'
    path.write_text(XML)
    for scene in (fakefur_mi.load_file(str(path)), load_scene(str(path))):
        assert sorted(s.id() for s in scene.shapes()) == ['ball', 'ball_shell']
        img = np.array(mi.render(scene, spp=4))
        assert np.all(np.isfinite(img))
    script = tmp_path / 'ball.py'
    script.write_text(
        'import mitsuba as mi\n'
        'def make_scene():\n'
        "    return {'type': 'scene', 'integrator': {'type': 'path'},\n"
        "            'sensor': {'type': 'perspective', 'film': {'type': 'hdrfilm',\n"
        "                       'width': 16, 'height': 16},\n"
        "                       'to_world': mi.ScalarTransform4f().look_at(\n"
        "                           origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1])},\n"
        "            'ambient': {'type': 'constant'},\n"
        "            'ball': {'type': 'sphere', 'bsdf': {'type': 'fakefur', 'length': 0.08,\n"
        "                     'radius_base': 1e-4, 'radius_tip': 5e-5, 'density': 41700.0,\n"
        "                     'shell': True}}}\n")
    scene = load_scene(str(script))
    assert sorted(s.id() for s in scene.shapes()) == ['ball', 'ball_shell']


@pytest.mark.parametrize('old, new, message', [
    ('<integrator type="path"><integer name="max_depth" value="4"/></integrator>',
     '<integrator type="direct"/>', 'needs an integrator'),
    # a shape without an id (as XML shapes often are) is named by its kind
    ('<shape type="sphere" id="ball">', '<shape type="disk">',
     'grows over meshes, spheres and cylinders, not over the unnamed disk$'),
    ('<shape type="sphere" id="ball">', '<shape type="disk" id="rug">',
     r'not over shape "rug" \(a Disk\)$'),
    ('<shape type="sphere" id="ball">', '<shape type="sphere">',
     'the fur layer of the unnamed sphere needs the hair length'),
])
def test_xml_layer_error_is_one_line(variant_llvm_ad_rgb, tmp_path, old, new, message):
    path = tmp_path / 'bad.xml'
    text = XML.replace(old, new)
    if 'hair length' in message:  # hair_area instead of the length and radii
        for name in ('length', 'radius_base'):
            text = re.sub(f'<float name="{name}" value="[^"]*"/>', '', text)
        text = re.sub('<float name="radius_tip" value="[^"]*"/>',
                      '<float name="hair_area" value="1.2e-5"/>', text)
    assert text != XML
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as e:
        load_scene(str(path))
    assert '\n' not in str(e.value)


@pytest.mark.parametrize('kind', ['sphere', 'mesh', 'mesh, vertex hair'])
def test_scalar_variant_renders_the_layer(variant_scalar_rgb, kind, tmp_path):
    """In scalar variants too, over a sphere and over a mesh (the cow: its shell built
    from Dr.Jit's scalar arrays, the skin found under it by the ray-triangle test of
    the face under the shell's, then a trace). With the hair direction a vertex
    attribute (the cow combed to a PLY, curved) rays that pass the skin in the layer
    must not read the coat's textures on the skin they missed (a mesh attribute of no
    shape: it crashed the process)."""
    if kind == 'mesh, vertex hair':
        from fakefur_mi.comb import comb_mesh_file
        comb_mesh_file('tests/data/cow.obj', str(tmp_path / 'cow.ply'))
        d = cow_scene(8)
        d['ball'] = {'type': 'ply', 'filename': str(tmp_path / 'cow.ply'), 'bsdf': coat(
            tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'},
            tangent_space='world', length=0.05, curved=True)}
        scene = fakefur_mi.load_dict(d)
        skin = next(s for s in scene.shapes() if s.id() == 'ball')
        assert skin.bsdf().has_divergence
    else:
        scene = fakefur_mi.load_dict(cow_scene(8) if kind == 'mesh' else
                                     sphere_scene(coat(), res=8))
    shell = shell_of(scene)
    assert shell.is_mesh() == kind.startswith('mesh')
    if kind.startswith('mesh'):
        assert shell.face_count() == next(s for s in scene.shapes()
                                          if s.id() == 'ball').face_count()
    img = np.array(mi.render(scene, spp=2))
    assert img.shape[:2] == (8, 8) and np.all(np.isfinite(img)) and img.max() > 0


# -- (d) differentiable -------------------------------------------------------------

@pytest.mark.parametrize('skin,integrator', [('sphere', 'prb'), ('mesh', 'prb'),
                                               ('sphere', 'path')])
def test_a_layered_scene_is_freed_after_a_gradient_through_it(variant_llvm_ad_rgb, skin,
                                                              integrator):
    """Once the user drops a scene whose gradient went through the layer, its shell and
    coat are gone. Dr.Jit keeps a differentiable symbolic conditional's functions in the
    AD graph, which the coat's grad-enabled parameters keep alive: while the shell's
    branches held the shell, the two kept each other alive for good, past Python's
    collector, and Dr.Jit traced them into every later call on BSDFs (run before
    test_view and test_fit, this module made test_fit's fits fail, and the process was
    killed at 24 GB)."""
    d = cow_scene(16) if skin == 'mesh' else sphere_scene(coat(), res=16)
    d['integrator']['type'] = integrator
    scene = fakefur_mi.load_dict(d)
    params = mi.traverse(scene)
    key = 'ball.bsdf.density.value'
    dr.enable_grad(params[key])
    params.update()
    dr.backward(dr.sum(mi.render(scene, params, spp=2, seed=1), axis=None))
    assert float(dr.grad(params[key])[0]) != 0.0
    shell = shell_of(scene).bsdf()
    refs = [weakref.ref(shell), weakref.ref(shell.coat)]
    del scene, params, shell
    gc.collect()
    assert [r() for r in refs] == [None, None]


def test_outline_gradient_matches_finite_differences(variant_llvm_ad_rgb):
    """d(sum of the outline ring)/d(density) through the layer (prbvolpath, reverse
    mode) against central differences of the same seed's renders."""
    res = 32
    d = sphere_scene(coat(), integrator='prb', res=res)
    d['ambient']['radiance'] = 1.0
    scene = fakefur_mi.load_dict(d)
    assert str(scene.integrator()).startswith('PRBVolpath')
    params = mi.traverse(scene)
    key = 'ball.bsdf.density.value'
    base = float(params[key][0])
    ys, xs = np.mgrid[0:res, 0:res]
    rad = np.hypot(xs + 0.5 - res / 2, ys + 0.5 - res / 2) / (res / 2)
    ring = (rad > 0.86) & (rad < 0.92)
    weights = mi.TensorXf(np.repeat(ring[..., None], 3, axis=2).astype(np.float32))

    def ring_sum(value, spp=256):
        params[key] = value
        params.update()
        return float(np.array(mi.render(scene, params, spp=spp, seed=5))[..., :3][ring].sum())

    eps = 0.05 * base
    fd = (ring_sum(base + eps) - ring_sum(base - eps)) / (2 * eps)
    params[key] = mi.Float(base)
    dr.enable_grad(params[key])
    params.update()
    img = mi.render(scene, params, spp=256, seed=5)
    dr.backward(dr.sum(img * weights, axis=None))
    grad = float(dr.grad(params[key])[0])
    assert fd != 0.0
    assert abs(grad - fd) < 0.05 * abs(fd), (grad, fd)


def integrator_properties(integrator):
    """(max_depth, rr_depth, hide_emitters, id) of a path or volpath integrator (from its
    text: Mitsuba's C++ integrators hold the depths privately) or of a prb or prbvolpath
    one (Python integrators, with the depths as attributes)."""
    text = str(integrator)
    if hasattr(integrator, 'rr_depth'):
        depths = [int(integrator.max_depth), int(integrator.rr_depth)]
    else:
        depths = [int(re.search(k + r'\s*=\s*(\d+)', text).group(1))
                  for k in ('max_depth', 'rr_depth')]
    depths = [-1 if d >= 2 ** 31 else d for d in depths]
    return (*depths, bool(integrator.hide_emitters), integrator.id())


@pytest.mark.parametrize('kind, volumetric_kind', [('path', 'VolumetricSimplePath'),
                                                   ('prb', 'PRBVolpath')])
@pytest.mark.parametrize('prop, value', [('max_depth', 7), ('max_depth', -1), ('rr_depth', 2),
                                         ('hide_emitters', True), ('id', 'my_integrator')])
def test_the_loaders_keep_every_property_of_the_integrator(variant_llvm_ad_rgb, kind,
                                                          volumetric_kind, prop, value):
    """path and prb become volpath and prbvolpath under the layer with every property
    they take, each set alone to a value other than its default: the new integrator
    has it, and the others at their defaults, as the scene without the layer has them."""
    d = sphere_scene(coat(shell=False))
    d['integrator'] = {'type': kind, prop: value}
    plain = mi.load_dict(d)
    d['ball']['bsdf']['shell'] = True
    layered = fakefur_mi.load_dict(d)
    assert str(layered.integrator()).startswith(volumetric_kind + 'Integrator')
    assert integrator_properties(layered.integrator()) == \
        integrator_properties(plain.integrator())


@pytest.mark.parametrize('variant', ['llvm_ad_rgb', 'scalar_rgb'])
def test_a_coat_that_asks_for_the_layer_says_so_under_mitsubas_own_loader(variant, capfd):
    """mi.load_dict cannot grow the shell: the coat that asks for it warns once, when a
    render first evaluates it, naming the package's loaders; the package's loader grows
    it, and then nothing is said. Its image is the coat's alone, as the coat without
    "shell" renders it."""
    from conftest import set_variant_or_skip
    set_variant_or_skip(variant)

    def logged():
        out = capfd.readouterr()
        return out.out + out.err

    res = 8 if variant.startswith('scalar') else 48
    d = sphere_scene(coat(), integrator='path', res=res)
    d['ball']['bsdf']['id'] = 'fur'
    logged()
    plain = mi.load_dict(d)
    images = [np.array(mi.render(plain, spp=2, seed=s)) for s in (0, 1)]
    log = logged()
    assert log.count('fakefur: the coat "fur" asks for the fur layer ("shell"), which this '
                     'scene has not got') == 1, log
    assert 'fakefur_mi.load_file' in log
    d_off = sphere_scene(coat(shell=False), integrator='path', res=res)
    alone = np.array(mi.render(mi.load_dict(d_off), spp=2, seed=0))
    # the same render but for float32 round-off (the LLVM backend's parallel sums)
    assert np.allclose(images[0], alone, rtol=1e-5, atol=1e-6)
    logged()
    grown = fakefur_mi.load_dict(d)
    mi.render(grown, spp=1)
    assert 'asks for the fur layer' not in logged()
    # a coat without an id (nested in XML) is named as one, not as 'the coat ""'
    mi.render(mi.load_string('''<scene version="3.0.0"><integrator type="path"/>
        <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="4"/>
        <integer name="height" value="4"/></film></sensor><emitter type="constant"/>
        <shape type="sphere"><bsdf type="fakefur"><boolean name="shell" value="true"/>
        <float name="length" value="0.1"/><float name="radius_base" value="0.01"/>
        <float name="radius_tip" value="0.005"/></bsdf></shape></scene>'''), spp=1)
    log = logged()
    assert 'fakefur: a coat without an id asks for the fur layer' in log and '""' not in log
