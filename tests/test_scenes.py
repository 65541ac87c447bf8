"""The Dachshund mesh and the case-study scenes."""

import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, 'scenes')

from fakefur_mi.scenes import dachshund, make_dachshund  # noqa: E402

NAMES = list(dachshund.SCENES)


def read_ply(path):
    with open(path, 'rb') as f:
        data = f.read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    header = data[:end].decode('ascii').splitlines()
    nv = int(next(h for h in header if h.startswith('element vertex')).split()[-1])
    nf = int(next(h for h in header if h.startswith('element face')).split()[-1])
    props = [h.split()[-1] for h in header if h.startswith('property float')]
    v = np.frombuffer(data, '<f4', nv * len(props), end).reshape(nv, len(props))
    f = np.frombuffer(data, dtype=[('n', 'u1'), ('i', '<i4', 3)], count=nf,
                      offset=end + v.nbytes)
    return dict(zip(props, v.T)), f['i'].astype(np.int64)


@pytest.fixture(scope='module')
def mesh():
    return read_ply(os.path.join(SCENES, 'meshes', 'dachshund.ply'))


def test_mesh_reproduces_exactly(tmp_path):
    """scenes/make_dachshund.py rebuilds the committed PLY and OBJ byte for byte."""
    v, n, uv, hair, f = make_dachshund.build()
    make_dachshund.write_ply(tmp_path / 'd.ply', v, n, uv, hair, f)
    make_dachshund.write_obj(tmp_path / 'd.obj', v, n, uv, f)
    for ext in ('ply', 'obj'):
        committed = open(os.path.join(SCENES, 'meshes', f'dachshund.{ext}'), 'rb').read()
        assert (tmp_path / f'd.{ext}').read_bytes() == committed, ext


def test_mesh_is_closed_and_oriented(mesh):
    p, f = mesh
    assert 20000 <= len(f) <= 80000
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    # watertight and consistently wound: each directed edge once, its twin once
    keys = directed[:, 0] * (1 << 32) + directed[:, 1]
    twins = directed[:, 1] * (1 << 32) + directed[:, 0]
    assert len(np.unique(keys)) == len(keys)
    assert np.all(np.isin(twins, keys))
    nv, ne = len(p['x']), len(keys) // 2
    assert nv - ne + len(f) == 2  # one closed surface of genus 0
    pos = np.stack([p['x'], p['y'], p['z']], 1)
    a, b, c = pos[f[:, 0]], pos[f[:, 1]], pos[f[:, 2]]
    assert np.sum(a * np.cross(b, c)) / 6 > 0  # outward normals enclose a positive volume


def test_mesh_is_a_dachshund(mesh):
    """Long and low, with short legs, and centred as the scenes expect."""
    p, _ = mesh
    size = np.array([np.ptp(p['x']), np.ptp(p['y']), np.ptp(p['z'])])
    assert size[0] > 2.8 * size[1] and size[1] > 1.5 * size[2]
    assert np.allclose([p['x'].min() + p['x'].max(), p['y'].min() + p['y'].max()], 0,
                       atol=1e-3)
    assert p['y'].min() > dachshund.FLOOR_Y
    # the legs: below the belly, the body is four narrow columns
    low = p['y'] < p['y'].min() + 0.15 * size[1]
    xs = np.sort(p['x'][low])
    gaps = np.diff(xs)
    assert np.sum(gaps > 0.15 * size[0]) == 1  # front and back pairs, far apart
    # the nose is the frontmost point, at head height
    nose = np.argmax(p['x'])
    assert p['y'][nose] > 0.0


def profile(p, xs, half=0.5):
    """(top, bottom) of the mid-plane (|z| < 0.3) slice at each x, and its width."""
    x, y, z = p['x'], p['y'], p['z']
    out = []
    for x0 in xs:
        m = (np.abs(z) < 0.3) & (np.abs(x - x0) < half)
        out.append((y[m].max(), y[m].min(), 2 * np.abs(z[np.abs(x - x0) < half]).max()))
    return np.array(out)


def test_mesh_has_dachshund_anatomy(mesh):
    """The breed's proportions, measured on the mesh (scene units, nose at +x)."""
    p, _ = mesh
    ground = p['y'].min()
    trunk = profile(p, np.arange(-8.0, 6.5, 1.0))
    withers = trunk[:, 0].max() - ground
    # a long back: croup to withers more than twice the height at the withers
    back = p['x'][(np.abs(p['z']) < 0.3) & (p['y'] > ground + 0.8 * withers)]
    back = back[back < 7]
    assert (back.max() - back.min()) > 2.0 * withers
    # short legs, deep chest: the chest reaches to about a third of the height
    chest_bottom = trunk[8:13, 1].min()  # x = 0 .. 4
    clearance = chest_bottom - ground
    assert 0.2 * withers < clearance < 0.4 * withers
    # the belly tucked up behind the chest; the keel of the breastbone in front
    belly_bottom = trunk[1:5, 1].min()  # x = -7 .. -4
    assert belly_bottom > chest_bottom + 0.6
    front = p['x'][(np.abs(p['z']) < 0.3) & (p['y'] > chest_bottom) &
                   (p['y'] < chest_bottom + 0.3 * withers)]
    legs = p['x'][(p['y'] < ground + 0.5) & (p['x'] > 0)]
    assert front.max() > legs.max() - 0.3  # the chest stands as far forward as the paws
    # a long head with a stop: the skull's top drops steeply to the muzzle, which
    # then slopes gently to the nose
    head = profile(p, [9.5, 11.0, 12.0, 13.0, 14.0])[:, 0]
    steep = head[1] - head[2]
    gentle = (head[2] - head[4]) / 2
    assert steep > 2 * gentle and gentle > 0
    assert p['x'].max() - 8.0 > 0.2 * (p['x'].max() - p['x'].min())  # the head: a fifth
    # long drooping ears: from the skull down to below the jaw
    ear = (p['x'] > 8.4) & (p['x'] < 10.4) & (np.abs(p['z']) > 1.2)
    assert p['y'][ear].min() < profile(p, [12.0])[0, 1] - 0.5
    # thighs: the hind quarters are wider than the waist
    waist = profile(p, [-4.0])[0, 2]
    hips = 2 * np.abs(p['z'][(np.abs(p['x'] + 6.5) < 1.0) & (p['y'] < 0.5)]).max()
    assert hips > waist
    # paws: each leg ends wider (front to back) than its shank
    low = p['y'] < ground + 0.3
    shank = (p['y'] > ground + 1.2) & (p['y'] < ground + 1.6)
    for side in (p['x'] > 0, p['x'] < 0):
        for zs in (p['z'] > 0, p['z'] < 0):
            m = side & zs
            assert np.ptp(p['x'][m & low]) > 1.2 * np.ptp(p['x'][m & shank])
    # a tapering tail
    tail = profile(p, [-10.5, -12.0, -13.5])[:, 2]
    assert tail[0] > tail[1] > tail[2] and tail[2] < 0.5 * tail[0]


def test_normals_uvs_hair(mesh):
    p, _ = mesh
    n = np.stack([p['nx'], p['ny'], p['nz']], 1)
    h = np.stack([p['hair_x'], p['hair_y'], p['hair_z']], 1)
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-4)
    assert np.allclose(np.linalg.norm(h, axis=1), 1, atol=1e-4)
    assert p['u'].min() >= 0 and p['u'].max() <= 1 and p['v'].min() >= 0 and p['v'].max() <= 1
    lift = np.degrees(np.arcsin(np.clip(np.sum(n * h, axis=1), -1, 1)))
    expected = np.degrees(np.arctan(make_dachshund.HAIR_LIFT))
    assert np.allclose(lift, expected, atol=0.5)  # out of the skin, at the set angle


def test_hair_flows_like_a_coat(mesh):
    p, _ = mesh
    x, y = p['x'], p['y']
    n_y = p['ny']
    h = np.stack([p['hair_x'], p['hair_y'], p['hair_z']], 1)
    back = (np.abs(x) < 6) & (n_y > 0.95)
    assert np.mean(h[back, 0] < -0.8) > 0.95  # along the back, to the tail
    flank = (np.abs(x) < 6) & (np.abs(p['nz']) > 0.95)
    assert np.mean((h[flank, 0] < -0.2) & (h[flank, 1] < -0.2)) > 0.9  # back and down
    legs = (y < y.min() + 0.2 * np.ptp(y)) & (np.abs(n_y) < 0.5)  # the legs' sides
    assert np.mean(h[legs, 1] < -0.5) > 0.9  # down the legs
    head_top = (x > 9.5) & (x < 11.5) & (n_y > 0.9)
    assert head_top.sum() > 10 and np.mean(h[head_top, 0] < -0.7) > 0.9  # nose -> back
    ear = (x > 8.4) & (x < 10.4) & (np.abs(p['z']) > 1.2) & (y < 3.0) & (y > 0.3)
    assert ear.sum() > 10 and np.mean(h[ear, 1] < -0.5) > 0.8  # down the ears


@pytest.mark.parametrize('name', NAMES)
def test_xml_and_python_scenes_agree(variant_llvm_ad_rgb, name):
    """scenes/NAME.xml and scenes/NAME.py are the same scene, parameter by parameter."""
    import importlib.util
    import mitsuba as mi
    xml = mi.traverse(mi.load_file(os.path.join(SCENES, f'dachshund_{name}.xml')))
    spec = importlib.util.spec_from_file_location('s', os.path.join(SCENES,
                                                                   f'dachshund_{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    py = mi.traverse(mi.load_dict(module.make_scene()))
    keys = [k for k in xml.keys() if not k.startswith('object_')]
    assert set(keys) == set(k for k in py.keys() if not k.startswith('object_'))
    assert len(keys) > 30
    for k in keys:
        a, b = xml[k], py[k]
        if hasattr(a, 'matrix'):
            a, b = a.matrix, b.matrix
        a, b = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
        assert np.allclose(a, b, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(a).max())), k


def test_table1_parameters(variant_llvm_ad_rgb):
    """The figure scenes carry Table 1 and the figures' colours (sRGB decoded)."""
    import colour
    import mitsuba as mi
    for fig, (hair, skin) in dachshund.FIGURES.items():
        p = mi.traverse(mi.load_file(os.path.join(SCENES, f'dachshund_{fig}.xml')))
        for k, v in (('kd', 0.5), ('ks', 0.5), ('kd_skin', 1.0), ('density', dachshund.FIGURE_DENSITY),
                     ('hair_area', 0.15)):
            assert abs(p[f'dog.bsdf.{k}.value'][0] - v) < 1e-6, k
        assert p['dog.bsdf.hair_count'][0] == 100
        for k, c in (('hair_color', hair), ('skin_color', skin)):
            lin = colour.cctf_decoding(np.array(c) / 255, function='sRGB')
            assert np.allclose(np.array(p[f'dog.bsdf.{k}.value']).ravel(), lin, atol=1e-5)
        m = np.array(p['sensor.to_world'].matrix).reshape(4, 4)
        assert np.allclose(m[:3, 3], [1, 1, -45], atol=1e-4)


def test_the_closeup_has_the_fur_layer_with_table1s_coat(variant_llvm_ad_rgb):
    """The close-up gives Table 1's hair area as hairs HAIR_LENGTH long, so that the
    fur layer past the skin grows (fakefur_mi's loader: a shell at the hairs' height,
    over curved skin, volpath), and Mitsuba's own loader renders the same coat alone."""
    import mitsuba as mi
    import fakefur_mi
    path = os.path.join(SCENES, 'dachshund_closeup.xml')
    p = mi.traverse(mi.load_file(path))
    length = p['dog.bsdf.length.value'][0]
    area = length * (p['dog.bsdf.radius_base.value'][0] + p['dog.bsdf.radius_tip.value'][0])
    assert length == pytest.approx(dachshund.HAIR_LENGTH, rel=1e-6)
    assert area == pytest.approx(0.15, rel=1e-6)
    assert p['dog.bsdf.density.value'][0] == dachshund.FIGURE_DENSITY
    scene = fakefur_mi.load_file(path)
    shells = [s for s in scene.shapes() if s.id().endswith('_shell')]
    assert len(shells) == 1 and 'Volumetric' in str(scene.integrator())
    dog = next(s for s in scene.shapes() if s.id() == 'dog')
    assert dog.bsdf().curved and shells[0].face_count() == dog.face_count()
    # the shell stands past the skin (the tips of hairs 0.3 long, lifted 11 degrees)
    grow = np.array(shells[0].bbox().max) - np.array(dog.bbox().max)
    assert np.all(grow > 0.02) and np.all(grow < dachshund.HAIR_LENGTH)


def test_python_scene_rejects_unknown_parameter():
    with pytest.raises(TypeError):
        dachshund.make_scene('fig4', densty=2)
    with pytest.raises(ValueError, match='unknown Dachshund scene'):
        dachshund.make_scene('fig7')


def hue_of(linear_rgb):
    from fakefur_mi.metrics import lab
    L = lab(np.asarray(linear_rgb, np.float64)[None, None])[0, 0]
    return np.degrees(np.arctan2(L[2], L[1])) % 360


def hue_distance(a, b):
    d = abs(a - b) % 360
    return min(d, 360 - d)


# the hue that strands of the figure's coat show: Figure 5's fur (hue 82.9) and skin
# (64.0) are both orange-yellow, and multi-bounce fibre strands of that coat over that
# skin read at 55-66 degrees, nearer the skin's, at every density and light of
# benchmarks/results/multiple_patch.md: light that bounces between hair and skin takes
# the colour of both, twice and more. Figures 4 and 6 read as their fur.
READS_AS = {'fig4': 'fur', 'fig5': 'skin', 'fig6': 'fur'}


@pytest.mark.parametrize('fig', sorted(READS_AS))
def test_figures_read_as_the_strands_of_their_coat_do(variant_llvm_ad_rgb, fig):
    """The default figure scenes show a dog of the hue that strands of its coat show:
    the CIELAB hue of its mean colour (pixels away from its outline) is nearer the fur's
    hue than the skin's for Figures 4 and 6, and nearer the skin's for Figure 5
    (READS_AS). Table 1 read literally (density 1) shows the skin's, as before."""
    import mitsuba as mi
    from scipy import ndimage
    from fakefur_mi import srgb8_to_linear
    from fakefur_mi.scene import set_resolution
    path = os.path.join(SCENES, f'dachshund_{fig}.xml')
    hair, skin = (hue_of(srgb8_to_linear(*c)) for c in dachshund.FIGURES[fig])
    sc = dachshund.make_scene(fig)
    del sc['floor']
    sc['integrator'] = {'type': 'aov', 'aovs': 'd:depth'}
    sc['sensor']['film'].update(width=160, height=80)
    depth = np.array(mi.render(mi.load_dict(sc), spp=4))[..., 0]
    dog = ndimage.binary_erosion(depth > 0, iterations=2)
    hues = {}
    for density in ('20', '1'):
        scene = mi.load_file(path, density=density)
        set_resolution(scene, (160, 80))
        img = np.array(mi.render(scene, spp=16, seed=1))[..., :3]
        hues[density] = hue_of(img[dog].mean(axis=0))
    print(f'{fig}: dog hue {hues["20"]:.1f} (Table 1 literally {hues["1"]:.1f}), fur '
          f'{hair:.1f}, skin {skin:.1f}')
    near, far = (hair, skin) if READS_AS[fig] == 'fur' else (skin, hair)
    assert hue_distance(hues['20'], near) < hue_distance(hues['20'], far)
    assert hue_distance(hues['1'], skin) < hue_distance(hues['1'], hair)
