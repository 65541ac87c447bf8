"""Hair direction on any mesh: tangent_space "comb" in the BSDF, and `fakefur comb`.

tests/data/cow.obj is a third-party animal mesh of the common kind: positions and
faces only, no UVs, no normals (the "cow" test model as shipped among pymeshlab's
sample meshes).
"""

import os
import subprocess
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from fakefur_numpy import comb_tangent
from helpers import point_interaction, upper

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COW = os.path.join(ROOT, 'tests', 'data', 'cow.obj')
DACHSHUND_OBJ = os.path.join(ROOT, 'scenes', 'meshes', 'dachshund.obj')


def read_obj(path):
    v, f = [], []
    for line in open(path):
        if line.startswith('v '):
            v.append([float(x) for x in line.split()[1:4]])
        elif line.startswith('f '):
            f.append([int(x.split('/')[0]) - 1 for x in line.split()[1:4]])
    return np.array(v), np.array(f)


def edges(f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_angles(field, e):
    c = np.clip(np.sum(field[e[:, 0]] * field[e[:, 1]], axis=1), -1, 1)
    return np.degrees(np.arccos(c))


@pytest.fixture(scope='module')
def cow():
    from fakefur_mi.comb import comb_field
    v, f = read_obj(COW)
    hair, normals = comb_field(v, f, comb=(0, 0, -1), lift=25.0)
    return v, f, hair, normals


def test_cow_is_the_common_case():
    text = open(COW).read()
    assert '\nvt ' not in text and '\nvn ' not in text  # positions and faces only


def test_combed_field_is_unit_and_lifted(cow):
    v, f, hair, n = cow
    assert np.all(np.isfinite(hair))
    assert np.allclose(np.linalg.norm(hair, axis=1), 1, atol=1e-9)
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-9)
    lift = np.degrees(np.arcsin(np.clip(np.sum(hair * n, axis=1), -1, 1)))
    assert np.allclose(lift, 25.0, atol=1e-6)
    # the normals are the surface's: each agrees with its faces' (area-weighted) normals
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    acc = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc, f[:, k], fn)
    acc /= np.linalg.norm(acc, axis=1, keepdims=True)
    assert np.median(np.sum(acc * n, axis=1)) > 0.99


def test_combed_field_is_no_rougher_than_the_surface(cow):
    """Between edge-connected vertices the hair turns less than the normals do."""
    v, f, hair, n = cow
    e = edges(f)
    a_hair, a_norm = edge_angles(hair, e), edge_angles(n, e)
    assert np.mean(a_hair) <= np.mean(a_norm), (np.mean(a_hair), np.mean(a_norm))
    for q in (50, 90, 95):
        assert np.percentile(a_hair, q) <= np.percentile(a_norm, q), q
    # and the raw intent, projected without smoothing, is rougher than the result
    from fakefur_mi.comb import intent_directions
    d = intent_directions(v, comb=(0, 0, -1))
    t = d - np.sum(d * n, axis=1, keepdims=True) * n
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    assert np.mean(edge_angles(t, e)) > np.mean(a_hair)


def test_comb_follows_the_intent(cow):
    """Combed head to tail: on the back the hair runs to the tail; down the legs."""
    v, f, hair, n = cow
    back = (n[:, 1] > 0.9) & (np.abs(v[:, 2]) < 0.4)
    assert back.sum() > 20 and np.mean(hair[back, 2] < -0.7) > 0.95
    legs = (v[:, 1] < v[:, 1].min() + 0.25 * np.ptp(v[:, 1])) & (np.abs(n[:, 1]) < 0.5)
    assert legs.sum() > 50 and np.mean(hair[legs, 1] < -0.5) > 0.9
    # away from a point: the hair points away from it
    from fakefur_mi.comb import comb_field
    nose = v[np.argmax(v[:, 2])]
    h2, _ = comb_field(v, f, origin=nose, down=0.0)
    far = np.linalg.norm(v - nose, axis=1) > 0.5
    away = np.sum(h2 * (v - nose), axis=1) > 0
    assert np.mean(away[far]) > 0.9


def test_seams_and_hourglass_vertices():
    """Vertices duplicated at UV seams get one direction; a vertex where two sheets
    touch at a point (not manifold) is split for the solver, not refused."""
    from fakefur_mi.comb import comb_field, read_mesh
    mi.set_variant('scalar_rgb')
    v, f, uv = read_mesh(DACHSHUND_OBJ)  # Mitsuba splits vertices at seams
    assert uv is not None
    hair, _ = comb_field(v, f, comb=(-1, 0, 0))
    _, inverse = np.unique(v, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    for k in np.nonzero(np.bincount(inverse) > 1)[0][:50]:
        same = hair[inverse == k]
        assert np.allclose(same, same[0], atol=1e-12)
    # two tetrahedra touching at the origin
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    v2 = np.concatenate([tet, -tet[1:]])
    f2 = np.concatenate([tf, np.where(tf == 0, 0, tf + 3)[:, ::-1]])
    h, n = comb_field(v2, f2, comb=(1, 1, 1), smooth=1.0)
    assert np.all(np.isfinite(h)) and np.allclose(np.linalg.norm(h, axis=1), 1)


def test_bad_comb_input():
    from fakefur_mi.comb import CombError, comb_field
    v, f = read_obj(COW)
    for kwargs, message in (({'lift': 90.0}, r'"lift" must be in \[0, 90\)'),
                            ({'down': -1.0}, r'"down" must be >= 0'),
                            ({'smooth': 0.0}, r'"smooth" must be > 0'),
                            ({'comb': (0, 0, 0)}, 'non-zero vector, got 0, 0, 0$')):
        with pytest.raises(CombError, match=message):
            comb_field(v, f, **kwargs)
    with pytest.raises(CombError, match='triangles of shape'):
        comb_field(v, f[:, :2])


# -- the BSDF's comb space ---------------------------------------------------------

@pytest.mark.parametrize('lift', [0.0, 20.0, 60.0])
def test_comb_space_matches_world_space(variants_all_rgb, lift):
    """tangent_space "comb" is the world tangent that the numpy twin's comb gives:
    at random shading frames, and where the comb is along the normal (T = N)."""
    rng = np.random.default_rng(int(lift) + 3)
    k = 24
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    comb = np.array([0.3, -0.8, 0.5])
    n[:3] = comb / np.linalg.norm(comb) * np.array([[1], [-1], [1]])  # the comb along N
    t_world = comb_tangent(comb, n, lift)
    e, l = upper(rng, k), upper(rng, k)
    combed = mi.load_dict({'type': 'fakefur', 'density': 3.0, 'tangent_space': 'comb',
                           'tangent': [float(c) for c in comb], 'lift': lift})
    # one world-space coat whose tangent is set per frame (an opaque value in the JIT
    # variants: one kernel for all frames, not one compiled per tangent)
    world = mi.load_dict({'type': 'fakefur', 'density': 3.0, 'tangent_space': 'world',
                          'tangent': [1.0, 0.0, 0.0]})
    params = mi.traverse(world)
    ctx = mi.BSDFContext()
    for i in range(k):
        t = mi.Vector3f(*[float(c) for c in t_world[i]])
        if dr.is_jit_v(mi.Float):
            dr.make_opaque(t)
        params['tangent'] = t
        params.update()
        si = point_interaction(e[i], n[i])
        wo = mi.Vector3f(*[float(c) for c in l[i]])
        got = np.array(combed.eval(ctx, si, wo)).ravel()
        want = np.array(world.eval(ctx, si, wo)).ravel()
        assert np.all(want > 0)
        assert np.allclose(got, want, rtol=2e-4, atol=1e-7), (i, got, want)


def test_comb_space_from_xml(variant_llvm_ad_rgb):
    bsdf = mi.load_string("""<bsdf version="3.0.0" type="fakefur">
        <string name="tangent_space" value="comb"/>
        <vector name="tangent" value="-1, 0, 0"/>
        <float name="lift" value="30"/>
    </bsdf>""")
    params = mi.traverse(bsdf)
    assert 'lift.value' in params.keys() and abs(params['lift.value'][0] - 30) < 1e-6


# -- renders: no per-triangle speckle ------------------------------------------------

def cow_scene(shape, bsdf, integrator=None):
    T = mi.ScalarTransform4f
    return mi.load_dict({
        'type': 'scene', 'integrator': integrator or {'type': 'path', 'max_depth': 4},
        'sensor': {'type': 'perspective', 'fov': 35,
                   'to_world': T().look_at(origin=[3.2, 0.6, 1.2], target=[0, -0.05, 0],
                                           up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': 128, 'height': 96}},
        'cow': dict(shape, bsdf=bsdf),
        'key': {'type': 'directional', 'direction': [-1, -1, -0.3], 'irradiance': 2.5},
        'amb': {'type': 'constant', 'radiance': 0.3}})


def test_combed_render_has_no_speckle(variant_llvm_ad_rgb, tmp_path):
    """The structure a render has at the pixel scale, with the Monte Carlo noise taken
    out (the mean product of the high-passed images of two independent renders):
    the default local tangent on a mesh without UVs speckles; the combed field
    (written by comb_mesh_file, or tangent_space "comb" in the BSDF) has a third
    less. Pixels at occlusion edges (where the depth jumps) are left out: every
    render has structure there. (Measured: local 0.096, combed 0.064, a constant
    world tangent 0.023, a diffuse cow 0.028; what the combed coat has above the
    diffuse cow is its highlight turning with the combed flow over a coarse mesh.
    With multiple scattering on: 0.044, 0.039 and 0.025.)"""
    from scipy import ndimage
    from fakefur_mi.comb import comb_mesh_file
    ply = str(tmp_path / 'cow.ply')
    comb_mesh_file(COW, ply, comb=(0, 0, -1))
    obj = {'type': 'obj', 'filename': COW}
    combed = {'type': 'ply', 'filename': ply}
    depth = np.array(mi.render(cow_scene(combed, {'type': 'diffuse'},
                                         {'type': 'aov', 'aovs': 'd:depth'}), spp=16))[..., 0]
    cow = depth > 0
    jumps = np.abs(ndimage.laplace(np.where(cow, depth, 0.0))) > 0.05
    mask = ndimage.binary_erosion(cow, iterations=2) & ~ndimage.binary_dilation(jumps)
    assert mask.sum() > 1500

    def structure(bsdf, shape):
        scene = cow_scene(shape, bsdf)
        hp = []
        for seed in (1, 2):
            y = np.array(mi.render(scene, spp=64, seed=seed)).mean(axis=2)
            hp.append(y - ndimage.gaussian_filter(y, 1.0))
        y = np.array(mi.render(scene, spp=64, seed=3)).mean(axis=2)
        return np.sqrt(max(np.mean((hp[0] * hp[1])[mask]), 0.0)) / np.mean(y[mask])

    # single scattering: the multiply scattered light adds a smooth term that dilutes
    # (but does not remove) the speckle; the tangent's own effect is measured without it
    fur = {'type': 'fakefur', 'density': 10.0, 'multiple_scattering': False}
    local = structure(fur, obj)
    constant = structure(dict(fur, tangent=[0.0, -0.3, -1.0], tangent_space='world'), obj)
    field = structure(dict(fur, tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'},
                           tangent_space='world'), combed)
    comb_space = structure(dict(fur, tangent=[0.0, 0.0, -1.0], tangent_space='comb'), obj)
    print(f'structure: local {local:.3f}, constant world {constant:.3f}, combed field '
          f'{field:.3f}, comb space {comb_space:.3f}')
    assert local > 3 * constant  # the speckle the issue reports
    assert field < 0.75 * local and comb_space < 0.75 * local


def fakefur_cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_comb_command(tmp_path):
    """`fakefur comb` with its defaults writes a PLY that Mitsuba reads as vertex_hair,
    with the user's umask."""
    out = tmp_path / 'cow.ply'
    old = os.umask(0o022)
    try:
        r = fakefur_cli('comb', COW, '-o', str(out), '--lift', '15')
    finally:
        os.umask(old)
    assert r.returncode == 0, r.stderr
    assert 'along -0' not in r.stderr and 'along 0,0,-1' in r.stderr  # the default comb
    assert (os.stat(out).st_mode & 0o777) == 0o644
    assert not [f for f in os.listdir(tmp_path) if f.startswith('.fakefur-')]
    mi.set_variant('scalar_rgb')
    mesh = mi.load_dict({'type': 'ply', 'filename': str(out)})
    assert mesh.has_attribute('vertex_hair')
    p = mi.traverse(mesh)
    n = np.array(p['vertex_normals']).reshape(-1, 3)
    h = np.array(mesh.attribute_buffer('vertex_hair')).reshape(-1, 3)
    assert len(h) == 2904
    lift = np.degrees(np.arcsin(np.clip(np.sum(n * h, axis=1), -1, 1)))
    assert np.allclose(lift, 15, atol=0.05)  # float32 in the file
    r = fakefur_cli('comb', str(tmp_path / 'none.obj'), '-o', str(out))
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and 'does not exist' in r.stderr
