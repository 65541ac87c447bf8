"""Strands only where a scene needs them (fakefur_mi.hybrid): the coat split between
strands and fake fur for one camera."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from fakefur_mi import hybrid as H

DENSITY, LENGTH, RB, RT = 41700.0, 0.08, 1e-4, 5e-5


def scene(distance, res=64):
    return {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 2},
            'sensor': {'type': 'perspective', 'fov': 30,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -distance, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': res, 'height': res}},
            'ball': {'type': 'sphere', 'bsdf': {
                'type': 'fakefur', 'density': DENSITY, 'length': LENGTH, 'radius_base': RB,
                'radius_tip': RT, 'hair_count': 0, 'tangent': [1, 1, 3],
                'multiple_scattering': False}},
            'ambient': {'type': 'constant', 'radiance': 0.3}}


def weight_numpy(cam, p, n, density, radius, hpp=1.0, px=1.0, sil=0.2, margin=0.0):
    """An independent numpy statement of the weight (fakefur_mi.hybrid's docstring)."""
    o = np.array(cam.origin)
    rel = p - o
    z = rel @ np.array(cam.forward)
    zs = np.maximum(z, 1e-6)
    x = np.abs(rel @ np.array(cam.right)) - margin
    y = np.abs(rel @ np.array(cam.up)) - margin
    seen = (z > -margin) & (x <= 1.05 * zs * cam.tan_half_x) & (y <= 1.05 * zs * cam.tan_half_y)
    v = -rel / np.linalg.norm(rel, axis=1, keepdims=True)
    cos = np.sum(n * v, axis=1)
    pixel = 2 * zs * cam.tan_half_x / cam.width
    hairs = density * pixel ** 2 / np.maximum(np.abs(cos), 1e-3)
    width = 2 * radius / pixel
    ramp = lambda x, lo, hi: np.clip(np.log(hi / np.maximum(x, 1e-30)) / np.log(hi / lo), 0, 1)  # noqa: E731
    res = np.maximum(ramp(hairs, hpp, 4 * hpp), 1 - ramp(width, px / 4, px))
    res = np.where(cos > 0, res, 0.0)
    s = ramp(np.abs(cos), sil, 2 * sil) if sil > 0 else 0.0
    return np.where(seen, np.maximum(res, s), 0.0)


def sphere_points(n, rng):
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p


@pytest.mark.parametrize('distance', [1.12, 1.6, 2.5, 4.5])
def test_weight_matches_its_statement(variant_llvm_ad_rgb, distance):
    cam = H.Camera.from_dict(scene(distance)['sensor'])
    rng = np.random.default_rng(0)
    p = sphere_points(20000, rng)
    w = np.array(H.strand_weight(cam, mi.Point3f(p.T.astype(np.float32)),
                                   mi.Vector3f(p.T.astype(np.float32)), DENSITY, 7.5e-5,
                                   margin=0.16))
    expect = weight_numpy(cam, p, p, DENSITY, 7.5e-5, margin=0.16)
    assert np.mean(np.abs(w - expect) > 1e-3) < 1e-3
    assert 0.0 <= w.min() and w.max() <= 1.0


def test_weight_is_what_the_criteria_say(variant_llvm_ad_rgb):
    """Close up (0.01 hairs per pixel) all that is seen is strands; far away (9 hairs
    per pixel) only the outline is; nothing behind the camera or out of frame."""
    for distance, centre in ((1.12, 1.0), (4.5, 0.0)):
        cam = H.Camera.from_dict(scene(distance, res=128)['sensor'])
        p = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        w = np.array(H.strand_weight(cam, mi.Point3f(p.T.astype(np.float32)),
                                       mi.Vector3f(p.T.astype(np.float32)), DENSITY, 7.5e-5))
        assert w[0] == pytest.approx(centre)
        assert w[2] == 0.0  # facing away, out of the outline band
    cam = H.Camera.from_dict(scene(4.5, res=128)['sensor'])
    limb = [math.sqrt(1 - 1 / 4.5 ** 2), -1 / 4.5, 0.0]  # N.V = 0 seen from the camera
    w = np.array(H.strand_weight(cam, mi.Point3f(*limb), mi.Vector3f(*limb), DENSITY, 7.5e-5))
    assert w[0] == 1.0  # the coat in silhouette


def test_density_is_split_between_strands_and_fake_fur(variant_llvm_ad_rgb, tmp_path):
    """Strands keep each root with probability w (density w D: their count matches
    D times the integral of w over the skin), and the skin's coat gets (1 - w) D
    from the fakefur_hybrid texture at every point."""
    d = scene(2.5, res=128)
    hybrid, kept = H.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    cam = H.Camera.from_dict(d['sensor'])
    rng = np.random.default_rng(1)
    p = sphere_points(400000, rng)
    margin = H.MARGIN_LENGTHS * LENGTH
    w = weight_numpy(cam, p, p, DENSITY, 7.5e-5, margin=margin)
    expect = DENSITY * 4 * math.pi * w.mean()
    sd = math.sqrt(expect) + DENSITY * 4 * math.pi * w.std() / math.sqrt(len(p))
    assert abs(len(kept) - expect) < 4 * sd, (len(kept), expect, sd)
    assert 0 < len(kept) < 0.5 * DENSITY * 4 * math.pi
    # the texture: (1 - w) D where the coat reads it
    loaded = mi.load_dict(hybrid)
    ball = next(s for s in loaded.shapes() if s.id() == 'ball')
    tex = ball.bsdf().texture('density')
    si = dr.zeros(mi.SurfaceInteraction3f, 1000)
    q = p[:1000].astype(np.float32)
    si.p = mi.Point3f(q.T)
    si.sh_frame = mi.Frame3f(mi.Vector3f(q.T))
    got = np.array(tex.eval_1(si))
    assert np.allclose(got, DENSITY * (1 - weight_numpy(cam, p[:1000], p[:1000], DENSITY,
                                                        7.5e-5, margin=margin)),
                       rtol=1e-4, atol=1e-2)
    # the kept roots are where w is: none where it is 0
    wk = weight_numpy(cam, kept.roots.astype(np.float64), kept.normals.astype(np.float64),
                      DENSITY, 7.5e-5, margin=margin)
    assert np.all(wk > 0)


def test_a_close_up_keeps_a_small_share_of_the_strands(variant_llvm_ad_rgb, tmp_path):
    d = scene(1.12, res=128)
    _, kept = H.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    full = DENSITY * 4 * math.pi
    assert 0.001 * full < len(kept) < 0.05 * full
    assert (tmp_path / 'ball_hybrid_strands.txt').exists()


def test_camera_needs_perspective(variant_llvm_ad_rgb):
    with pytest.raises(ValueError, match='perspective sensor'):
        H.Camera.from_dict({'type': 'orthographic'})


def test_camera_reads_any_fov_axis(variant_llvm_ad_rgb):
    """A 30 degree fov along y on a 64x32 film is tan(15 deg) * 2 along x."""
    film = {'type': 'hdrfilm', 'width': 64, 'height': 32}
    cam = H.Camera.from_dict({'type': 'perspective', 'fov': 30, 'fov_axis': 'y',
                                'film': film})
    t = math.tan(math.radians(15))
    assert cam.tan_half_y == pytest.approx(t, rel=1e-5)
    assert cam.tan_half_x == pytest.approx(2 * t, rel=1e-5)
    assert cam.width == 64


def test_the_hybrid_refuses_the_fur_layer(variant_llvm_ad_rgb, tmp_path):
    """The layer's BSDF follows rays to the skin without the strands: refused."""
    d = scene(2.5)
    d['ball']['bsdf']['shell'] = True
    with pytest.raises(ValueError, match='does not combine with the fur layer'):
        H.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))


# -- the split along a path: what a ray crosses, and the strands' shadow -----------

def test_a_path_at_the_outline_meets_the_full_coat(variant_llvm_ad_rgb, tmp_path):
    """A camera ray near the outline runs over several hair heights of skin, from the
    silhouette's strands into the ramp and the fake fur: the share of hairs it meets,
    kept strands before the skin and then the coat's fake fur along it, is the full
    coat's (a coat of strands grown with the same seed), bin by bin in |N.V| at the
    skin point; taking w at the skin point alone leaves out a tenth of it or more
    below |N.V| = 0.2."""
    import fakefur_mi
    from fakefur_mi.model import coat as coat_model, split
    from fakefur_mi import strands as S
    d = scene(4.5, res=128)
    d['ball']['bsdf']['curved'] = True
    hybrid, kept = H.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    full = S.grow(mi.load_dict({'type': 'sphere'}), DENSITY, LENGTH, RB, RT, seed=0,
                  tangent=(1, 1, 3))
    S.write(full, str(tmp_path / 'full.txt'), str(tmp_path / 'full.npy'))
    sensor = mi.load_dict(d['sensor'])
    k = 3  # rays per pixel side
    ys, xs = np.mgrid[0:128 * k, 0:128 * k]
    uv = mi.Point2f(((xs.ravel() + 0.5) / (128 * k)).astype(np.float32),
                    ((ys.ravel() + 0.5) / (128 * k)).astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5, 0.5))
    loaded = fakefur_mi.load_dict(hybrid)
    ball = next(s for s in loaded.shapes() if s.id() == 'ball')
    skin = mi.load_dict({'type': 'scene', 'ball': ball}).ray_intersect(ray)
    t_skin = np.array(skin.t)

    def strands_first(curve, tangents):
        shape = S.strands_shape(d['ball']['bsdf'], curve, tangents, 'goldman')
        t = np.array(mi.load_dict({'type': 'scene', 's': shape}).ray_intersect(ray).t)
        return np.isfinite(t) & (t < np.where(np.isfinite(t_skin), t_skin, np.inf) * (1 - 1e-6))

    ref = strands_first(str(tmp_path / 'full.txt'), str(tmp_path / 'full.npy'))
    part = strands_first(str(tmp_path / 'ball_hybrid_strands.txt'),
                         str(tmp_path / 'ball_hybrid_tangents.npy'))
    valid = skin.is_valid()
    p = ball.bsdf().fur_params(skin, valid)
    along = np.array(coat_model.fur_opacity(skin.wi, split.with_density(p, p.hybrid.fake(skin.wi))))
    point = np.array(coat_model.fur_opacity(skin.wi, p))  # p.density: (1 - w) D at the point
    e = np.array([0.0, -4.5, 0.0])[None, :] - np.array(skin.p).T  # to the camera
    nv = np.sum(np.array(skin.sh_frame.n).T * e, axis=1) / np.linalg.norm(e, axis=1)
    ok = np.array(valid)
    for a, b in ((0.1, 0.15), (0.15, 0.2), (0.2, 0.25), (0.25, 0.3), (0.3, 0.4), (0.4, 0.6),
                 (0.6, 1.0)):
        m = ok & (nv >= a) & (nv < b)
        assert m.sum() > 500
        got = (part + (1 - part) * along)[m].mean()
        # the spread of the strands' own placement, from their coverage in 4 quarters
        quarter = np.arange(len(nv))[m] % 4
        spread = np.std([ref[m][quarter == q].mean() for q in range(4)], ddof=1) / 2
        assert abs(got - ref[m].mean()) < max(4 * spread, 0.015), (a, got, ref[m].mean())
        if b <= 0.2:
            assert ref[m].mean() - (part + (1 - part) * point)[m].mean() > 0.1


def test_the_split_coats_hair_makes_up_for_the_strands_shadow(variant_llvm_ad_rgb):
    """Split with strands, the coat takes alpha(E) and alpha(L) of its own share along
    each path, and its hair, which the integrator's shadow ray from the skin darkens by
    the strands' exp(-x_s(L)), sees 1 - s alpha(L) of the full coat over that (at least
    STRAND_SHADOW_MIN): against the float64 twin's curved coverage."""
    import fakefur_numpy as F
    from fakefur_mi.model import coat as coat_model, core, split
    coat = dict(density=DENSITY, length=LENGTH, radius_base=RB, radius_tip=RT)
    tangent, k = (1.0, 1.0, 3.0), (1.0, 0.0, 1.0)
    rng = np.random.default_rng(5)
    n = 400

    def dirs():
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    e, l = dirs(), dirs()
    share = lambda v: 0.3 + 0.5 * v  # noqa: E731  (the fake share, any function of v.z)
    p = core.FurParams()
    for name, value in coat.items():
        setattr(p, name, mi.Float(value))
    p.hair_area = core.hair_area(p.length, p.radius_base, p.radius_tip)
    p.hair_count = mi.Float(0.0)
    p.tangent = core.reference_tangent(mi.Vector3f(*tangent))
    p.curvature = tuple(mi.Float(c) for c in k)
    for name, value in (('kd', 0.4), ('ks', 0.3), ('exponent', 20.0), ('kd_skin', 0.7),
                        ('shadow', 0.5), ('reflect', 1.0), ('transmit', 1.0),
                        ('surface_attenuation', 0.0), ('surface_cos_min', 0.0),
                        ('surface_cos_max', 1.0)):
        setattr(p, name, mi.Float(value))
    p.hair_color = mi.Color3f(0.6, 0.3, 0.2)
    p.skin_color = mi.Color3f(1.0, 0.5, 0.5)
    p.specular_color = mi.Color3f(1.0)
    p.hybrid = split.HybridShare(lambda v: DENSITY * share(v.z), DENSITY)
    ev, lv = (mi.Vector3f(x.T.astype(np.float32)) for x in (e, l))
    diffuse, glossy = coat_model.eval_lobes(ev, lv, p)
    # the same coat with its E share as a plain density: its hair's shadow is
    # 1 - s alpha(L) of that density, and its glossy lobe differs only by the shadow
    plain = split.with_density(p, DENSITY * share(ev.z))
    plain.hybrid = None
    _, glossy_plain = coat_model.eval_lobes(ev, lv, plain)
    lit = np.array(glossy_plain)[0] > 1e-9  # where the specular cone reaches
    assert lit.mean() > 0.5
    ratio = np.array(glossy)[0][lit] / np.array(glossy_plain)[0][lit]
    # the twin: x(L) of the full coat; the shares scale it
    t = np.array(tangent) / np.linalg.norm(tangent)
    prm = dict(coat, hair_area=LENGTH * (RB + RT), hair_count=0)
    x_l = F.curved_coverage(l, t, prm, np.maximum(F.normal_curvature(l, k), 0.0), k)
    x_e = F.curved_coverage(e, t, prm, np.maximum(F.normal_curvature(e, k), 0.0), k)
    se, sl = share(e[:, 2]), share(l[:, 2])
    strands = np.maximum(np.exp(-(1 - sl) * x_l), coat_model.STRAND_SHADOW_MIN)
    expect = (1 - 0.5 * (1 - np.exp(-x_l))) / strands / (1 - 0.5 * (1 - np.exp(-se * x_l)))
    np.testing.assert_allclose(ratio, expect[lit], rtol=2e-3)
    assert np.mean(strands > coat_model.STRAND_SHADOW_MIN) > 0.5
    # the skin: (1 - alpha(E)) and (1 - alpha(L)) of the fake fur's own shares
    p_skin = split.with_density(p, p.density)
    p_skin.kd = mi.Float(0.0)
    diffuse_skin, _ = coat_model.eval_lobes(ev, lv, p_skin)
    skin = (np.exp(-se * x_e) * np.exp(-sl * x_l) * 0.7 * l[:, 2] / math.pi)[:, None] \
        * np.array([1.0, 0.5, 0.5])
    np.testing.assert_allclose(np.array(diffuse_skin).T, skin, rtol=2e-3, atol=1e-7)


def test_the_hybrid_renders_in_a_scalar_variant(variant_llvm_ad_rgb, tmp_path):
    """Split for a camera in a JIT variant (growing strands needs one), the hybrid
    scene loads and renders in scalar_rgb too (the strands' BSDF and the coat's split
    along the path point by point): its mean within the noise of the JIT render's."""
    import fakefur_mi
    if 'scalar_rgb' not in mi.variants():
        pytest.skip('scalar_rgb is not built into this Mitsuba')
    d = scene(4.5, res=8)
    d['ball']['bsdf']['curved'] = True
    hybrid, kept = H.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    assert len(kept) > 0
    jit = [np.array(mi.render(fakefur_mi.load_dict(hybrid), spp=32, seed=k)).mean()
           for k in range(6)]
    try:
        mi.set_variant('scalar_rgb')
        hybrid['sensor']['to_world'] = mi.ScalarTransform4f().look_at(
            origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1])
        img = np.array(mi.render(fakefur_mi.load_dict(hybrid), spp=32, seed=7))
    finally:
        mi.set_variant('llvm_ad_rgb')
    assert np.all(np.isfinite(img))
    assert abs(img.mean() - np.mean(jit)) < 4 * np.std(jit, ddof=1) * math.sqrt(1 + 1 / 6)
