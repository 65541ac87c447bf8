"""Curved skin (docs/MODEL.md, "Curved skin"): the coat's opacity over a curved skin,
the skin's curvature as the loaders measure it, and the opacity against strands."""

import math
import os

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import fakefur_numpy as F
import measure
from fakefur_mi.mesh import NO_FACE, face_neighbours, mesh_arrays
from helpers import point_interaction

COAT = dict(density=41700.0, length=0.25, radius_base=1e-4, radius_tip=5e-5)


def params(mi_, t, k, coat=COAT):
    from fakefur_mi.model import core
    p = core.FurParams()
    for name, value in coat.items():
        setattr(p, name, mi_.Float(value))
    p.hair_area = core.hair_area(p.length, p.radius_base, p.radius_tip)
    p.hair_count = mi_.Float(0.0)
    p.tangent = core.reference_tangent(mi_.Vector3f(*[float(c) for c in t]))
    p.curvature = None if k is None else tuple(mi_.Float(float(c)) for c in k)
    return p


def twin_prm(coat=COAT):
    return dict(coat, hair_area=coat['length'] * (coat['radius_base'] + coat['radius_tip']),
                hair_count=0)


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:8] = [[math.sqrt(1 - z * z), 0.0, z] for z in (1e-3, 1e-2, 0.05, 0.2, 0.5, 0.8, 0.99, 1.0)]
    return v


TANGENTS = [(1, 1, 3), (1, 0.2, 0.3), (0.3, -1, 0.02), (0, 0, 1)]
CURVATURES = [(1, 0, 1), (2.0, 0.5, 0.3), (-1, 0, 0.5), (4, 0, 0)]


@pytest.mark.parametrize('t', TANGENTS)
def test_curved_coverage_matches_the_geometry(variant_llvm_ad_rgb, t):
    """The 6-point rule against the paths and hairs built over each section's circle
    (tests/fakefur_numpy.py, 4000 points): sphere-like, saddle-free anisotropic,
    partly concave, strongly curved; hair standing, tilted, lying in the skin."""
    from fakefur_mi.model import curved as curved_model
    v = hemisphere(np.random.default_rng(3), 200)
    tn = np.array(t, np.float64) / np.linalg.norm(t)
    for k in CURVATURES:
        x = np.array(curved_model.curved_coverage(mi.Vector3f(v.T.astype(np.float32)), params(mi, t, k)))
        ref = F.curved_coverage(v, tn, twin_prm(), F.normal_curvature(v, k), k)
        np.testing.assert_allclose(x, ref, rtol=5e-4, err_msg=f'curvature {k}')
        assert np.all(np.isfinite(x))


def test_flat_skin_is_goldman(variant_llvm_ad_rgb):
    """Zero curvature gives D A_h g(V) exactly, and the coat's eval is unchanged."""
    from fakefur_mi.model import core, curved as curved_model
    rng = np.random.default_rng(4)
    v = hemisphere(rng, 300)
    for t in TANGENTS:
        p = params(mi, t, (0, 0, 0))
        vv = mi.Vector3f(v.T.astype(np.float32))
        x = np.array(curved_model.curved_coverage(vv, p))
        flat = np.array(core.coverage(vv, p.tangent, p.density, p.hair_area))
        np.testing.assert_allclose(x, flat, rtol=2e-6)
    base = dict(type='fakefur', length=0.25, radius_base=1e-4, radius_tip=5e-5,
                density=30000.0, tangent=[1, 0.4, 0.5])
    e, l = hemisphere(rng, 500), hemisphere(rng, 500)
    f0 = bsdf_eval(mi.load_dict(base), e, l)
    f1 = bsdf_eval(mi.load_dict(dict(base, curvature=[0, 0, 0], curvature_shear=[0, 0, 0])),
                   e, l)
    # x agrees to 2e-6; a shadow e^(-x u) at depth passes its round-off on times x (a
    # few at D A_h 4.5 here): 4e-6
    np.testing.assert_allclose(f1, f0, rtol=4e-6, atol=1e-9)


def framed(e, n=(0.0, 0.0, 1.0)):
    """Interactions with wi = e (local) in the frame of the world normal n."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(e))
    si.sh_frame = mi.Frame3f(mi.Vector3f(*[float(c) for c in n]))
    si.n = si.sh_frame.n
    si.wi = mi.Vector3f(e.T.astype(np.float32))
    return si


def bsdf_eval(bsdf, e, l, n=(0.0, 0.0, 1.0)):
    f = bsdf.eval(mi.BSDFContext(), framed(e, n), mi.Vector3f(l.T.astype(np.float32)))
    f = np.array(f).reshape(-1, dr.width(f))
    return np.broadcast_to(f, (f.shape[0], len(e))).T


@pytest.mark.parametrize('multiple', [False, True])
def test_eval_over_curved_skin_matches_numpy(variant_llvm_ad_rgb, multiple):
    """The coat with a world-space shape operator (and a hair field's divergence)
    against the float64 twin, its alpha(E) and alpha(L) built over the sections'
    circles: the operator reaches the shading frame of a tilted normal as K's quadratic
    form on the frame's axes."""
    rng = np.random.default_rng(5)
    kw = np.array([[1.2, 0.3, -0.2], [0.3, 0.4, 0.5], [-0.2, 0.5, 0.9]])
    n = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    d = dict(type='fakefur', length=0.25, radius_base=1e-4, radius_tip=5e-5,
             density=30000.0, tangent=[1, 0.4, 0.5], hair_count=0,
             multiple_scattering=multiple,
             curvature=[kw[0, 0], kw[1, 1], kw[2, 2]],
             curvature_shear=[kw[1, 2], kw[0, 2], kw[0, 1]], hair_divergence=0.7)
    bsdf = mi.load_dict(d)
    frame = mi.Frame3f(mi.Vector3f(*[float(c) for c in n]))
    s, t = (np.array(a, np.float64).ravel() for a in (frame.s, frame.t))
    prm = dict(F.DEFAULTS, density=30000.0, length=0.25, radius_base=1e-4, radius_tip=5e-5,
               hair_area=0.25 * 1.5e-4, tangent=(1, 0.4, 0.5), hair_count=0,
               multiple_scattering=multiple,
               curvature_local=(s @ kw @ s, s @ kw @ t, t @ kw @ t), divergence=0.7)
    e, l = hemisphere(rng, 300), hemisphere(rng, 300)
    ref = F.eval_fakefur(e, l, prm)
    np.testing.assert_allclose(bsdf_eval(bsdf, e, l, n), ref, rtol=1e-3, atol=1e-6)
    flat = F.eval_fakefur(e, l, {k: v for k, v in prm.items() if k != "curvature_local"})
    assert np.max(np.abs(flat - ref) / np.maximum(ref, 1e-6)) > 0.02  # the test sees the curvature


# -- the skin's curvature, as the loaders measure it ------------------------------------

def uv_sphere(radius, n_theta=48, n_phi=96):
    """A closed UV-sphere mesh (vertices, faces, outward normals)."""
    th = np.linspace(0, np.pi, n_theta + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing='ij')
    n = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    n = np.vstack([n, [[0, 0, 1], [0, 0, -1]]])
    top, bottom = len(n) - 2, len(n) - 1
    f = []
    for i in range(n_theta - 2):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            c, d = a + n_phi, b + n_phi
            f += [(a, c, b), (b, c, d)]
    for j in range(n_phi):
        f.append((top, j, (j + 1) % n_phi))
        last = (n_theta - 2) * n_phi
        f.append((bottom, last + (j + 1) % n_phi, last + j))
    return radius * n, np.array(f), n


def tube(radius, half, n_z=24, n_phi=96):
    """An open cylinder mesh along z."""
    z = np.linspace(-half, half, n_z)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    Z, P = np.meshgrid(z, ph, indexing='ij')
    n = np.stack([np.cos(P), np.sin(P), np.zeros_like(P)], -1).reshape(-1, 3)
    v = n * radius + np.stack([0 * Z, 0 * Z, Z], -1).reshape(-1, 3)
    f = []
    for i in range(n_z - 1):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            f += [(a, b, a + n_phi), (b, b + n_phi, a + n_phi)]
    return v, np.array(f), n


def quadratic_form(k, d):
    return np.einsum('vi,vij,vj->v', d, k, d) / np.einsum('vi,vi->v', d, d)


def test_shape_operator_of_a_sphere_and_a_cylinder():
    from fakefur_mi.curvature import packed, shape_operator
    rng = np.random.default_rng(6)
    v, f, n = uv_sphere(2.0)
    k = shape_operator(v, f, n)
    d = np.cross(n, rng.normal(size=n.shape))  # random tangent directions
    np.testing.assert_allclose(quadratic_form(k, d), 0.5, rtol=0.02)
    np.testing.assert_allclose(np.einsum('vij,vj->vi', k, n), 0.0, atol=1e-9)  # tangential
    diag, shear = packed(k)
    np.testing.assert_allclose(diag[:, 0] + diag[:, 1] + diag[:, 2], 1.0, rtol=0.02)
    v, f, n = tube(0.5, 1.0)
    k = shape_operator(v, f, n)
    inner = np.abs(v[:, 2]) < 0.9  # away from the open ends
    around = np.cross([0.0, 0.0, 1.0], n)
    along = np.tile([0.0, 0.0, 1.0], (len(n), 1))
    np.testing.assert_allclose(quadratic_form(k, around)[inner], 2.0, rtol=0.01)
    np.testing.assert_allclose(quadratic_form(k, along)[inner], 0.0, atol=0.01)
    # a surface with its normals flipped is concave: the operator changes sign
    np.testing.assert_allclose(quadratic_form(shape_operator(v, f, -n), around)[inner], -2.0,
                               rtol=0.01)


def write_obj(path, v, f, n):
    with open(path, 'w') as out:
        for p in v:
            out.write('v %.8f %.8f %.8f\n' % tuple(p))
        for q in n:
            out.write('vn %.8f %.8f %.8f\n' % tuple(q))
        for a, b, c in f + 1:
            out.write(f'f {a}//{a} {b}//{b} {c}//{c}\n')


def curved_coat(**kw):
    d = dict(type='fakefur', length=0.1, radius_base=1e-4, radius_tip=5e-5, density=1000.0,
             curved=True)
    d.update(kw)
    return d


def test_loaders_give_each_coat_its_skin_curvature(variant_llvm_ad_rgb, tmp_path):
    """``curved``: spheres I/R, cylinders (I - a a^T)/r, meshes per vertex (two mesh
    attributes, read by the coat), flat shapes nothing; a given curvature is kept."""
    import fakefur_mi
    v, f, n = uv_sphere(1.5, 24, 48)
    write_obj(tmp_path / 'ball.obj', v, f, n)
    scene = fakefur_mi.load_dict({
        'type': 'scene',
        'ball': {'type': 'sphere', 'radius': 2.0, 'bsdf': curved_coat()},
        'can': {'type': 'cylinder', 'radius': 0.5,
                'to_world': mi.ScalarTransform4f().rotate([1, 0, 0], 90),
                'bsdf': curved_coat(density=999.0)},  # identical coats would be merged
        'mesh': {'type': 'obj', 'filename': str(tmp_path / 'ball.obj'),
                 'bsdf': curved_coat(density=997.0)},
        'plane': {'type': 'rectangle', 'bsdf': curved_coat(density=998.0)},
        'twin': {'type': 'sphere', 'radius': 2.0, 'to_world': mi.ScalarTransform4f().translate(
            [5, 0, 0]), 'bsdf': curved_coat()},  # merged with ball's coat: same curvature
        'given': {'type': 'sphere', 'bsdf': curved_coat(curvature=[3, 3, 3])},
        'plain': {'type': 'sphere', 'bsdf': curved_coat(curved=False)},
    })
    shapes = {s.id(): s for s in scene.shapes()}
    p = mi.traverse(scene)
    np.testing.assert_allclose(np.array(p['ball.bsdf.curvature']).ravel(), [0.5] * 3, rtol=1e-6)
    np.testing.assert_allclose(np.array(p['ball.bsdf.curvature_shear']).ravel(), 0, atol=1e-7)
    # the cylinder's axis turned to -y: (I - y y^T) / 0.5
    np.testing.assert_allclose(np.array(p['can.bsdf.curvature']).ravel(), [2, 0, 2], atol=1e-5)
    np.testing.assert_allclose(np.array(p['plane.bsdf.curvature']).ravel(), 0, atol=1e-7)
    np.testing.assert_allclose(np.array(p['given.bsdf.curvature']).ravel(), [3] * 3)
    assert 'plain.bsdf.curvature' not in p
    mesh = shapes['mesh']
    assert mesh.has_attribute('vertex_curvature') and mesh.has_attribute('vertex_curvature_shear')
    # the coat reads them: the normal curvature at points of the mesh is 1/1.5
    si = mi.load_dict({'type': 'scene', 'm': mesh}).ray_intersect(
        mi.Ray3f(mi.Point3f(np.array([[0.3, -3, 0.2], [-0.5, -3, -0.4]], np.float32).T),
                 mi.Vector3f(0, 1, 0)))
    k = mesh.bsdf()._curvature(si, si.is_valid())
    np.testing.assert_allclose(np.array(k[0]), 1 / 1.5, rtol=0.03)
    np.testing.assert_allclose(np.array(k[2]), 1 / 1.5, rtol=0.03)
    np.testing.assert_allclose(np.array(k[1]), 0.0, atol=0.02)


@pytest.mark.parametrize('scene,message', [
    ({'ball': {'type': 'sphere', 'bsdf': {'type': 'fakefur', 'curved': True}}},
     'needs the layer\'s height'),
    ({'ball': {'type': 'sphere', 'bsdf': {'type': 'ref', 'id': 'coat'}},
      'ball2': {'type': 'sphere', 'radius': 2.0, 'bsdf': {'type': 'ref', 'id': 'coat'}}},
     'of different curvature'),
    ({'ball': {'type': 'sphere', 'bsdf': curved_coat(curvature=2.0)}},
     '"curvature" must be a 3-vector'),
    ({'ball': {'type': 'sphere', 'bsdf': {'type': 'fakefur', 'curvature': [1, 1, 1]}}},
     '"curvature" needs the layer\'s height'),
    ({'ball': {'type': 'sphere', 'bsdf': curved_coat(curved=False, hair_divergence=0.5)}},
     '"hair_divergence" counts the hairs over curved skin'),
    ({'ball': {'type': 'sphere', 'bsdf': {'type': 'fakefur', 'curved': True,
                                          'hair_divergence': 0.5}}},
     '"hair_divergence" needs the hair length'),
    # placed by instances, a curved coat would render flat: refused
    ({'group': {'type': 'shapegroup', 'dog': {'type': 'sphere', 'bsdf': curved_coat()}},
      'one': {'type': 'instance', 'shapegroup': {'type': 'ref', 'id': 'group'}}},
     'is on a shape placed by instances'),
])
def test_curvature_bad_input(variant_llvm_ad_rgb, scene, message):
    import fakefur_mi
    d = {'type': 'scene', 'coat': curved_coat()}
    d.update(scene)
    with pytest.raises(Exception, match=message):  # Mitsuba wraps errors from plugins
        fakefur_mi.load_dict(d)


def test_every_variant_evaluates_it(variants_all_rgb):
    """scalar_rgb and the JIT variants give the twin's value, and traverse hands Mitsuba
    its own types (the scalar variants take nothing else)."""
    d = curved_coat(curved=False, curvature=[1.0, 0.5, 2.0], curvature_shear=[0.1, 0.2, 0.3],
                    hair_count=0, hair_divergence=0.7)
    kw = np.array([[1.0, 0.3, 0.2], [0.3, 0.5, 0.1], [0.2, 0.1, 2.0]])  # the same K
    bsdf = mi.load_dict(d)
    params = mi.traverse(bsdf)
    assert isinstance(params['curvature'], mi.Vector3f)
    assert isinstance(params['curvature_shear'], mi.Vector3f)
    assert isinstance(params['hair_divergence.value'], mi.Float)
    frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    s, t = (np.array([float(c[0]) if hasattr(c, '__len__') else float(c) for c in a])
            for a in (frame.s, frame.t))
    prm = dict(F.DEFAULTS, density=1000.0, length=0.1, radius_base=1e-4, radius_tip=5e-5,
               hair_area=0.1 * 1.5e-4, hair_count=0,
               curvature_local=(s @ kw @ s, s @ kw @ t, t @ kw @ t), divergence=0.7)
    e = np.array([[0.6, 0.1, 0.2], [0.1, -0.3, 0.9]])
    l = np.array([[-0.3, 0.5, 0.4], [0.7, 0.2, 0.1]])
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    ref = F.eval_fakefur(e, l, prm)
    for i in range(2):
        si = point_interaction(e[i])
        f = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*[float(c) for c in l[i]]))
        got = np.array([float(f[k][0]) if hasattr(f[k], '__len__') else float(f[k])
                        for k in range(3)])
        np.testing.assert_allclose(got, ref[i], rtol=1e-3, atol=1e-7)


# -- against strands -----------------------------------------------------------------

@pytest.fixture(scope='module')
def strand_sphere(tmp_path_factory):
    from conftest import set_variant_or_skip
    set_variant_or_skip('llvm_ad_rgb')
    from fakefur_mi import strands as S
    tmp = tmp_path_factory.mktemp('curved')
    st = S.grow(mi.load_dict({'type': 'sphere'}), COAT_STRANDS['density'],
                COAT_STRANDS['length'], 1e-4, 5e-5, seed=0, tangent=TILT)
    S.write(st, str(tmp / 'c.txt'), str(tmp / 'c.npy'))
    return str(tmp / 'c.txt')


COAT_STRANDS = dict(density=13344.0, length=0.25, radius_base=1e-4, radius_tip=5e-5)
TILT = (1.0, 1.0, 0.51)  # T.z = 0.34: long hair lying low, as on the Dachshund


def test_opacity_over_a_sphere_matches_strands(variant_llvm_ad_rgb, strand_sphere):
    """The fraction of parallel rays that meet a strand before the skin of a unit sphere
    under long, low hair (D A_h = 0.5, l = 0.25, T.z = 0.34), binned by E.z, against
    the curved coat's mean alpha(E) at the same skin points: within 0.01 where
    E.z >= 0.2 and 0.02 below (measured: 0.012-0.017 too opaque at grazing, where the
    path crosses a long arc of the layer and the model keeps the skin point's hair
    direction for all of it, while the sphere's hair field turns along the arc),
    where Goldman's flat skin is 0.04 to 0.2 too opaque."""
    from fakefur_mi.model import coat as coat_model
    scene = mi.load_dict({'type': 'scene', 'c': {'type': 'linearcurve',
                                                 'filename': strand_sphere},
                          's': {'type': 'sphere'}})
    skin = mi.load_dict({'type': 'scene', 's': {'type': 'sphere'}})
    rng = np.random.default_rng(0)
    n = 1_000_000
    r = np.sqrt(rng.random(n)) * 0.998
    ph = rng.random(n) * 2 * np.pi
    o = np.stack([r * np.cos(ph), np.full(n, -5.0), r * np.sin(ph)], 1).astype(np.float32)
    ray = mi.Ray3f(mi.Point3f(o.T), mi.Vector3f(0, 1, 0))
    si = skin.ray_intersect(ray)
    hit = np.array(scene.ray_intersect(ray).t) < np.array(si.t) * (1 - 1e-6)
    e = si.to_local(-ray.d)
    curved = np.array(coat_model.fur_opacity(e, params(mi, TILT, (1, 0, 1), COAT_STRANDS)))
    flat = np.array(coat_model.fur_opacity(e, params(mi, TILT, None, COAT_STRANDS)))
    ez = np.array(e.z)
    for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.7), (0.7, 1.01)):
        m = (ez >= lo) & (ez < hi)
        measured = hit[m].mean()
        se = math.sqrt(measured * (1 - measured) / m.sum())
        tol = 0.01 if lo >= 0.2 else 0.02
        assert abs(curved[m].mean() - measured) < tol, (lo, hi, curved[m].mean(), measured, se)
        assert flat[m].mean() - measured > 0.03, (lo, hi, flat[m].mean(), measured)


def test_gradient_over_curved_skin_matches_finite_differences(variant_llvm_ad_rgb):
    """prb's gradient of a curved coat's image with respect to the density, against
    central differences of renders with the same seed (the curved count is
    differentiable in the coat's textures)."""
    import fakefur_mi

    def scene(density):
        return fakefur_mi.load_dict({
            'type': 'scene', 'integrator': {'type': 'prb', 'max_depth': 2},
            'sensor': {'type': 'perspective', 'fov': 30,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -4.5, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': 32, 'height': 32}},
            'ball': {'type': 'sphere', 'bsdf': curved_coat(density=density, length=0.25,
                                                           hair_count=0)},
            'ambient': {'type': 'constant', 'radiance': 1.0}})

    s = scene(10000.0)
    p = mi.traverse(s)
    key = 'ball.bsdf.density.value'
    dr.enable_grad(p[key])
    p.update()
    dr.backward(dr.mean(mi.render(s, p, spp=256, seed=1), axis=None))
    grad = float(dr.grad(p[key])[0])

    def mean(density):
        return float(dr.mean(mi.render(scene(density), spp=256, seed=1), axis=None).array[0])

    fd = (mean(10500.0) - mean(9500.0)) / 1000.0
    assert grad < 0 and abs(grad / fd - 1) < 0.02, (grad, fd)


def test_face_neighbours_share_the_edge_opposite_each_corner(variant_llvm_ad_rgb):
    """face_neighbours (the layer's walk over the skin): across corner k's edge (corners
    k + 1, k + 2) lies a face with both of its vertices, whose own entry points back;
    an edge of one face has none."""
    mesh = mi.load_dict({'type': 'obj', 'filename': 'tests/data/cow.obj'})
    _, f, _ = mesh_arrays(mi, mesh)
    nb = face_neighbours(f)
    assert nb.shape == f.shape
    edges = {}
    for i, face in enumerate(f):
        for k in range(3):
            edges.setdefault(frozenset((face[(k + 1) % 3], face[(k + 2) % 3])), []).append(i)
    for i, face in enumerate(f):
        for k in range(3):
            owners = edges[frozenset((face[(k + 1) % 3], face[(k + 2) % 3]))]
            if len(owners) == 2:
                j = owners[0] if owners[1] == i else owners[1]
                assert nb[i, k] == j and i in nb[j]
            else:
                assert nb[i, k] == NO_FACE
    # and a strip with a boundary
    strip = np.array([[0, 1, 2], [2, 1, 3]])
    assert face_neighbours(strip).tolist() == [[1, NO_FACE, NO_FACE], [NO_FACE, NO_FACE, 0]]


# -- the hair field's divergence (docs/MODEL.md, "The hair field's divergence") -------

RADIAL_CENTRE = np.array([-1.6, 0.0])  # outside the grid: no singularity on it
RADIAL_LIFT = 0.2  # sin of the hairs' elevation: long hair lying low, as on the Dachshund


def radial_grid(n=81, half=1.0):
    """A flat grid over [-half, half]^2 (normal +z) whose hair field is radial from
    RADIAL_CENTRE at elevation asin(RADIAL_LIFT): (vertices, faces, normals, hair)."""
    xs = np.linspace(-half, half, n)
    gx, gy = np.meshgrid(xs, xs, indexing='xy')
    v = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], 1)
    i = np.arange(n - 1)
    a = (i[None, :] + n * i[:, None]).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    radial = v[:, :2] - RADIAL_CENTRE
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    c = math.sqrt(1 - RADIAL_LIFT ** 2)
    hair = np.concatenate([c * radial, np.full((n * n, 1), RADIAL_LIFT)], 1)
    return v, f, np.tile([0.0, 0.0, 1.0], (n * n, 1)), hair


def test_hair_divergence_of_radial_and_turning_fields():
    """The per-vertex divergence of a radial field at elevation e is cos(e) / r (the
    closed form in the plane), of a field turning about a point 0, and of hair standing
    along spreading normals 0 (only the tangential part counts)."""
    from fakefur_mi.curvature import hair_divergence
    v, f, n, hair = radial_grid(41)
    r = np.linalg.norm(v[:, :2] - RADIAL_CENTRE, axis=1)
    inner = np.all(np.abs(v[:, :2]) < 0.95, axis=1)  # a boundary vertex sees half its faces
    div = hair_divergence(v, f, n, hair)
    c = math.sqrt(1 - RADIAL_LIFT ** 2)
    np.testing.assert_allclose(div[inner], c / r[inner], rtol=2e-3)
    swirl = hair.copy()
    swirl[:, 0], swirl[:, 1] = -hair[:, 1], hair[:, 0]  # turned by 90 degrees about z
    # (the linear interpolation's error: 3e-5 at the grid's 0.05 spacing, against 0.5-1.7)
    np.testing.assert_allclose(hair_divergence(v, f, n, swirl)[inner], 0.0, atol=1e-4)
    # the hair along the normal alone (standing, T_t = 0): no divergence of its own,
    # even where the normals spread (their spreading is the coat's thinning)
    bent = n.copy()
    bent[:, :2] = 0.3 * v[:, :2]
    bent /= np.linalg.norm(bent, axis=1, keepdims=True)
    np.testing.assert_allclose(hair_divergence(v, f, bent, bent), 0.0, atol=1e-12)


@pytest.mark.parametrize('divergence', [0.8, -0.6, 4.0])
def test_curved_coverage_with_divergence_matches_the_geometry(variant_llvm_ad_rgb,
                                                             divergence):
    """With the hair field's divergence the 6-point rule against the twin's 4000-point
    integral, over curved and flat skin (4.0: the hairs past 1/delta along them
    counted none)."""
    from fakefur_mi.model import curved as curved_model
    v = hemisphere(np.random.default_rng(5), 120)
    for t in ((1, 0.2, 0.3), (1, 1, 3)):
        tn = np.array(t, np.float64) / np.linalg.norm(t)
        for k in ((1, 0, 1), (0, 0, 0), (2.0, 0.5, 0.3)):
            p = params(mi, t, k)
            p.divergence = mi.Float(divergence)
            x = np.array(curved_model.curved_coverage(mi.Vector3f(v.T.astype(np.float32)), p))
            ref = F.curved_coverage(v, tn, twin_prm(), F.normal_curvature(v, k), k,
                                    divergence=divergence)
            np.testing.assert_allclose(x, ref, rtol=5e-4, err_msg=f'{t} {k}')
            plain = F.curved_coverage(v, tn, twin_prm(), F.normal_curvature(v, k), k)
            assert np.all(np.abs(ref / plain - 1) > 0.02)  # the divergence moved it


def strand_counts(tmp_path, hair, seed):
    """Rays from the radial grid's skin, cosine-distributed with L.z > 0.2 (the same rays
    for every field): the number of strands grown from ``hair`` that each meets, the
    curved coat's x(L) with the divergence that the loader gives it and without, and
    each ray's block of origins (16 blocks of 0.3 x 0.3)."""
    import fakefur_mi
    from fakefur_mi.model import coat as coat_model
    from fakefur_mi import strands as S
    from fakefur_mi.comb import write_ply
    v, f, n, _ = radial_grid()
    write_ply(str(tmp_path / 'grid.ply'), v, n, hair, f)
    coat = {'type': 'fakefur', 'density': DIV_COAT[0], 'length': DIV_COAT[1],
            'radius_base': DIV_COAT[2], 'radius_tip': DIV_COAT[3], 'curved': True,
            'tangent': {'type': 'mesh_attribute', 'name': 'vertex_hair'},
            'tangent_space': 'world'}
    scene = fakefur_mi.load_dict({'type': 'scene', 'grid': {
        'type': 'ply', 'filename': str(tmp_path / 'grid.ply'), 'bsdf': coat}})
    grid = scene.shapes()[0]
    assert grid.has_attribute('vertex_hair_divergence')
    assert 'hair_divergence.scale' in mi.traverse(grid.bsdf())  # its mesh_attribute texture
    st = S.grow(grid, *DIV_COAT, seed=seed)
    S.write(st, str(tmp_path / 'c.txt'), str(tmp_path / 'c.npy'))
    hairs = mi.load_dict({'type': 'scene', 'c': {'type': 'linearcurve',
                                                 'filename': str(tmp_path / 'c.txt')}})
    rng = np.random.default_rng(1)
    m = 200_000
    xy = rng.uniform(-0.6, 0.6, (m, 2))
    o = np.concatenate([xy, np.full((m, 1), 1.0)], 1).astype(np.float32)
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(o.T), mi.Vector3f(0, 0, -1)))
    l_loc = mi.warp.square_to_cosine_hemisphere(mi.Point2f(rng.random((2, m)).astype(np.float32)))
    keep = np.array(l_loc.z) > 0.2
    # every strand along each ray (one hair is 8e-4 wide at most)
    count = measure.crossings(hairs, np.array(si.p).T[keep], np.array(si.to_world(l_loc)).T[keep])
    p = grid.bsdf().fur_params(si, si.is_valid())
    x = np.array(coat_model.fur_coverage(l_loc, p))
    p.divergence = None
    x_plain = np.array(coat_model.fur_coverage(l_loc, p))
    block = (np.floor((xy[:, 0] + 0.6) / 0.3) * 4 + np.floor((xy[:, 1] + 0.6) / 0.3)).astype(int)
    return count, x[keep], x_plain[keep], block[keep]


DIV_COAT = (4000.0, 0.3, 4e-4, 2e-4)  # D, l, r_b, r_t: the Dachshund's hair, D A_h = 0.72


def test_coverage_with_divergence_matches_strands(variant_llvm_ad_rgb, tmp_path):
    """How many strands rays from the skin meet when the hair field is radial (the
    grid's, divergence cos(e) / r = 0.4-0.8 where the rays start) as a share of how
    many they meet under a uniform field of the same elevation, against the curved
    coat's x(L) the same way (the mean count: no Poisson assumption; the share cancels
    the 3-4 % that Mitsuba's linear curves of this radius show fewer than x(L) even
    under a uniform field): within 4 standard errors (from the 16 blocks of ray
    origins), where the coat without the divergence says no change and the strands
    show 8-9 % fewer."""
    _, _, _, radial = radial_grid()
    uniform = np.tile([math.sqrt(1 - RADIAL_LIFT ** 2), 0.0, RADIAL_LIFT], (len(radial), 1))
    c_r, x_r, plain_r, block = strand_counts(tmp_path, radial, seed=2)
    # the same roots under both fields (one seed): their placement's noise cancels
    c_u, x_u, plain_u, block_u = strand_counts(tmp_path, uniform, seed=2)
    assert np.array_equal(block, block_u)
    np.testing.assert_allclose(x_u, plain_u)  # a uniform field has no divergence
    def share(sel):
        return c_r[sel].sum() / c_u[sel].sum(), x_r[sel].sum() / x_u[sel].sum()
    measured, model = share(slice(None))
    blocks = np.array([share(block == b) for b in range(16)])
    se = np.std(blocks[:, 0] - blocks[:, 1], ddof=1) / math.sqrt(16)
    print(f'radial / uniform: strands {measured:.4f}, coat {model:.4f}, se {se:.4f}')
    assert abs(measured - model) < 4 * se, (measured, model, se)
    assert 0.05 < 1 - measured < 0.15 and abs(plain_r.sum() / x_u.sum() - 1) < 1e-3
    assert 1 - measured > 10 * se, (measured, se)
