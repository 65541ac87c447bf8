"""Strands only where a scene needs them (fakefur_mi.lod): the coat split between
strands and fake fur for one camera."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from fakefur_mi import lod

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
    """An independent numpy statement of the weight (lod's docstring)."""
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
    cam = lod.Camera.from_dict(scene(distance)['sensor'])
    rng = np.random.default_rng(0)
    p = sphere_points(20000, rng)
    w = np.array(lod.strand_weight(cam, mi.Point3f(p.T.astype(np.float32)),
                                   mi.Vector3f(p.T.astype(np.float32)), DENSITY, 7.5e-5,
                                   margin=0.16))
    expect = weight_numpy(cam, p, p, DENSITY, 7.5e-5, margin=0.16)
    assert np.mean(np.abs(w - expect) > 1e-3) < 1e-3
    assert 0.0 <= w.min() and w.max() <= 1.0


def test_weight_is_what_the_criteria_say(variant_llvm_ad_rgb):
    """Close up (0.01 hairs per pixel) all that is seen is strands; far away (9 hairs
    per pixel) only the outline is; nothing behind the camera or out of frame."""
    for distance, centre in ((1.12, 1.0), (4.5, 0.0)):
        cam = lod.Camera.from_dict(scene(distance, res=128)['sensor'])
        p = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        w = np.array(lod.strand_weight(cam, mi.Point3f(p.T.astype(np.float32)),
                                       mi.Vector3f(p.T.astype(np.float32)), DENSITY, 7.5e-5))
        assert w[0] == pytest.approx(centre)
        assert w[2] == 0.0  # facing away, out of the outline band
    cam = lod.Camera.from_dict(scene(4.5, res=128)['sensor'])
    limb = [math.sqrt(1 - 1 / 4.5 ** 2), -1 / 4.5, 0.0]  # N.V = 0 seen from the camera
    w = np.array(lod.strand_weight(cam, mi.Point3f(*limb), mi.Vector3f(*limb), DENSITY, 7.5e-5))
    assert w[0] == 1.0  # the coat in silhouette


def test_density_is_split_between_strands_and_fake_fur(variant_llvm_ad_rgb, tmp_path):
    """Strands keep each root with probability w (density w D: their count matches
    D times the integral of w over the skin), and the skin's coat gets (1 - w) D
    from the fakefur_lod texture at every point."""
    d = scene(2.5, res=128)
    hybrid, kept = lod.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    cam = lod.Camera.from_dict(d['sensor'])
    rng = np.random.default_rng(1)
    p = sphere_points(400000, rng)
    margin = lod.MARGIN_LENGTHS * LENGTH
    w = weight_numpy(cam, p, p, DENSITY, 7.5e-5, margin=margin)
    expect = DENSITY * 4 * math.pi * w.mean()
    sd = math.sqrt(expect) + DENSITY * 4 * math.pi * w.std() / math.sqrt(len(p))
    assert abs(len(kept) - expect) < 4 * sd, (len(kept), expect, sd)
    assert 0 < len(kept) < 0.5 * DENSITY * 4 * math.pi
    # the texture: (1 - w) D where the coat reads it
    loaded = mi.load_dict(hybrid)
    ball = next(s for s in loaded.shapes() if s.id() == 'ball')
    tex = ball.bsdf().m_textures['density']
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
    _, kept = lod.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
    full = DENSITY * 4 * math.pi
    assert 0.001 * full < len(kept) < 0.05 * full
    assert (tmp_path / 'ball_lod_strands.txt').exists()


def test_camera_needs_perspective_along_x(variant_llvm_ad_rgb):
    with pytest.raises(ValueError, match='perspective sensor with fov_axis x'):
        lod.Camera.from_dict({'type': 'orthographic'})


def test_the_hybrid_refuses_the_fur_layer(variant_llvm_ad_rgb, tmp_path):
    """The layer's BSDF follows rays to the skin without the strands: refused."""
    d = scene(2.5)
    d['ball']['bsdf']['shell'] = True
    with pytest.raises(ValueError, match='does not combine with the fur layer'):
        lod.hybrid_scene(d, 'ball', tmp_path, tangent=(1, 1, 3))
