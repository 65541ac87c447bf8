"""The crowd (fakefur_mi/plugins/fakefur_herd.py, scenes/crowd.py): one coat for many dogs, each with a
coat of its own through ``fakefur_herd`` textures."""

import importlib.util
import os
import subprocess
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from conftest import ALL, set_variant_or_skip
from fakefur_mi.plugins import fakefur_herd as crowd

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, 'scenes')


def crowd_scene(**params):
    spec = importlib.util.spec_from_file_location('crowd_scene',
                                                  os.path.join(SCENES, 'crowd.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make_scene(**params)


# -- the pattern against a numpy statement of it -------------------------------------

def hash_numpy(ix, iy, iz):
    m = np.uint64(0xFFFFFFFF)
    u = lambda x: np.asarray(x, np.uint64) & m  # noqa: E731
    h = u(u(ix * np.uint64(73856093)) ^ u(iy * np.uint64(19349663)) ^
          u(iz * np.uint64(83492791)))
    h = u((h ^ (h >> np.uint64(13))) * np.uint64(1274126177))
    h = h ^ (h >> np.uint64(16))
    return (h & np.uint64(0xFFFFFF)).astype(np.float64) / 16777216.0


def noise_numpy(p):
    f = np.floor(p)
    t = p - f
    s = t * t * (3 - 2 * t)
    i = f.astype(np.uint64)
    acc = 0.0
    for corner in np.ndindex(2, 2, 2):
        w = np.prod([s[:, k] if c else 1 - s[:, k] for k, c in enumerate(corner)], axis=0)
        acc = acc + w * hash_numpy(*(i[:, k] + np.uint64(c) for k, c in enumerate(corner)))
    return acc


def smooth(a, b, x):
    t = np.clip((x - a) / (b - a), 0, 1)
    return t * t * (3 - 2 * t)


def mask_numpy(q, pattern, offset):
    # the noise's coordinates rounded as the kernel's float32 rounds them (about 4e-4
    # at the lattice offset of 4096), the rest in float64
    q32, o32 = np.float32(q), np.float32(offset)
    n = lambda f: noise_numpy((q32 * np.float32(f) + o32).astype(np.float64))  # noqa: E731
    if pattern == 'dapple':
        return smooth(0.58, 0.66, n(0.55))
    if pattern == 'brindle':
        return 0.85 * smooth(0.5, 0.9, np.sin(q[:, 0] * 4.5 + 10.0 * n(0.5)))
    if pattern == 'piebald':
        return smooth(0.55, 0.6, n(0.16))
    return np.zeros(len(q))


@pytest.mark.parametrize('pattern', crowd.PATTERNS)
def test_the_pattern_is_what_it_says(variant_llvm_ad_rgb, pattern):
    rng = np.random.default_rng(1)
    q = rng.uniform([-14, -4.7, -2], [14, 4.7, 2], (4000, 3))
    offset = np.array([4100.5, 4200.25, 4150.75])
    got = crowd.pattern_mask(mi.Vector3f(q.T.astype(np.float32)),
                             mi.Float(crowd.PATTERNS.index(pattern)),
                             mi.Vector3f(*[float(c) for c in offset]))
    want = mask_numpy(q.astype(np.float32).astype(np.float64), pattern, offset)
    # float32 against float64: the sin of brindle's stripes moves by 1e-4 at most
    assert np.allclose(np.array(got), want, atol=2e-3)
    if pattern != 'solid':
        assert 0.05 < want.mean() < 0.7  # a pattern, not all or nothing


def test_noise_is_smooth_and_in_range(variant_llvm_ad_rgb):
    x = np.linspace(4096, 4106, 20001)
    n = noise_numpy(np.stack([x, x * 0 + 4097.3, x * 0 + 4098.1], 1))
    assert n.min() >= 0 and n.max() < 1
    assert np.abs(np.diff(n)).max() < 5e-3 * 2  # continuous: 1/2000 of a cell a step


# -- the textures find each dog ------------------------------------------------------

def points_on(count):
    """(dog index, points on it, the same points in its frame, the hair direction there)
    for every dog, from Mitsuba's own instance transforms of the mesh's own samples;
    and the mesh's surface interactions at them (in the mesh's frame)."""
    mesh = mi.load_dict({'type': 'ply', 'filename': os.path.join(SCENES, 'meshes',
                                                                 'dachshund.ply')})
    rng = np.random.default_rng(3)
    ps = mesh.sample_position(0.0, mi.Point2f(rng.random((2, 200)).astype(np.float32)))
    scene = mi.load_dict({'type': 'scene', 'm': mesh})
    si = scene.ray_intersect(mi.Ray3f(ps.p + ps.n * 1e-3, -ps.n))
    hit = np.array(si.is_valid())
    local_p = np.array(si.p, np.float64).T
    hair = np.array(mesh.eval_attribute_3('vertex_hair', si), np.float64).T
    d = crowd_scene(count=count)
    out = []
    for i in range(count):
        m = np.array(d[f'dog_{i:03d}']['to_world'].matrix, np.float64).reshape(4, 4)
        out.append((i, local_p @ m[:3, :3].T + m[:3, 3], local_p, hair @ m[:3, :3].T))
    points_on.keep = scene  # si.shape points into it
    return out, si, hit


def texture(channel, count):
    extra = {'density': 100.0} if channel == 'density' else {}
    return mi.load_dict({'type': 'fakefur_herd', 'count': count, 'channel': channel,
                         **extra})


def interaction(p):
    si = dr.zeros(mi.SurfaceInteraction3f, len(p))
    si.p = mi.Point3f(p.T.astype(np.float32))
    return si


@pytest.mark.parametrize('count', [1, 7, 101])
def test_each_point_reads_its_own_dog(variant_llvm_ad_rgb, count):
    """The density texture at world points on dog i is THIN..1 of D by the height in
    dog i's own frame, and the hair colour is dog i's pattern there."""
    density = texture('density', count)
    hair = texture('hair_color', count)
    dogs = crowd.layout(count)
    dogs_at, _, hit = points_on(count)
    assert hit.all()
    for i, world, local, _ in dogs_at[:: max(1, count // 12)]:
        si = interaction(world)
        want = 100.0 * (crowd.THIN + (1 - crowd.THIN) * smooth(*crowd.BELLY_Y, local[:, 1]))
        assert np.allclose(np.array(density.eval_1(si)), want, rtol=1e-4, atol=1e-3), i
        base, _, alt, _ = crowd.coat_colours(dogs[i])
        m = mask_numpy(local, dogs[i].pattern, crowd.noise_offset(dogs[i]))
        want = base[None, :] + m[:, None] * (alt - base)[None, :]
        got = np.array(hair.eval(si)).T
        assert np.abs(got - want).max() < 3e-3, i


def test_the_tangent_turns_with_the_dog(variant_llvm_ad_rgb):
    """The instance's to_world applied to the mesh's vertex_hair (Mitsuba's own
    transform) is the tangent channel's direction."""
    tangent = texture('tangent', 16)
    dogs_at, si, hit = points_on(16)
    assert hit.all()
    for i, world, _, want in dogs_at[::3]:
        si.p = mi.Point3f(world.T.astype(np.float32))  # the mesh's point, on dog i
        got = np.array(tangent.eval_3(si)).T
        assert np.allclose(got, want, atol=1e-4), i


def test_no_two_dogs_alike(variant_llvm_ad_rgb):
    """Every pair of the 101 differs by 5 % of its colour or more: in colouring, shade,
    pattern or its pattern's noise."""
    dogs = crowd.layout(101)
    q = np.random.default_rng(0).uniform([-14, -4.7, -2], [14, 4.7, 2], (2000, 3))
    looks = []
    for d in dogs:
        base, _, alt, _ = crowd.coat_colours(d)
        m = mask_numpy(q, d.pattern, crowd.noise_offset(d))
        looks.append(base[None, :] + m[:, None] * (alt - base)[None, :])
    for a in range(len(dogs)):
        for b in range(a):  # 5 % of the two's mean colour, at least
            diff = np.abs(looks[a] - looks[b]).mean() / (0.5 * (looks[a] + looks[b]).mean())
            assert diff > 0.05, (a, b, diff)
    assert {d.pattern for d in dogs} == set(crowd.PATTERNS)
    assert {d.colouring for d in dogs} == set(crowd.COLOURINGS)


def test_every_dog_stands_in_its_cell(variant_llvm_ad_rgb):
    """No dog reaches out of its cell at any yaw: the texture's lookup by cell holds."""
    for count in (1, 2, 16, 50, 101):
        for i, world, _, _ in points_on(count)[0][:: max(1, count // 10)]:
            cols, rows = crowd.grid(count)
            r = np.floor(world[:, 2] / crowd.CELL + 0.5 * rows)
            c = np.floor(world[:, 0] / crowd.CELL + 0.5 * cols - 0.5 * (r % 2))
            assert np.all(r * cols + c == i), (count, i)


# -- the scenes ---------------------------------------------------------------------

def test_xml_and_python_crowds_agree(variant_llvm_ad_rgb):
    xml = mi.traverse(mi.load_file(os.path.join(SCENES, 'crowd.xml')))
    py = mi.traverse(mi.load_dict(crowd_scene()))
    keys = [k for k in xml.keys() if not k.startswith('object_')]
    assert set(keys) == set(k for k in py.keys() if not k.startswith('object_'))
    for k in keys:
        a, b = xml[k], py[k]
        if hasattr(a, 'matrix'):
            a, b = a.matrix, b.matrix
        assert np.allclose(np.array(a, np.float64), np.array(b, np.float64), rtol=1e-5,
                           atol=1e-4), k
    s = mi.load_file(os.path.join(SCENES, 'crowd.xml'))
    assert sum(sh.class_name() == 'Instance' for sh in s.shapes()) == 101


@pytest.mark.parametrize('variant', ALL)
def test_the_crowd_renders_in_every_variant(variant):
    """Two dogs at a few pixels in each variant, the scalar ones (one lane, Python
    indices) included: finite, not negative, lit."""
    set_variant_or_skip(variant)
    d = crowd_scene(count=2, width=12, height=8, spp=4)
    img = np.array(mi.render(mi.load_dict(d), spp=4 if variant.startswith('scalar') else 16))
    assert np.isfinite(img).all() and (img >= 0).all()
    assert img.mean() > 0.01


@pytest.mark.parametrize('defines,message', [
    (['count=0'], '"count" must be 1 to 101, got 0'),
    (['count=1', 'density=-5'], '"density" must be > 0'),
    (['count=abc'], '"count" must be a number, got "abc"'),
    (['count=2.5'], '"count" must be a whole number, got "2.5"'),
    (['count=1', 'density=thick'], '"density" must be a number, got "thick"'),
])
def test_bad_define_is_one_line(tmp_path, defines, message):
    args = [a for define in defines for a in ('-D', define)]
    r = subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', 'render',
                        os.path.join(SCENES, 'crowd.py'), *args,
                        '-o', str(tmp_path / 'c.exr')], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode != 0
    errors = [ln for ln in r.stderr.splitlines() if 'error' in ln]
    assert len(errors) == 1 and message in errors[0], r.stderr
    assert not os.listdir(tmp_path)


def test_density_sets_the_coats_full_d(variant_llvm_ad_rgb):
    """-D density= (benchmarks/real_coat.py's real coats) is the full D the herd thins."""
    d = crowd_scene(count=3, density=20925.0)['coat']['density']
    tex = mi.load_dict(d)
    dogs_at, _, hit = points_on(3)
    assert hit.all()
    for _, world, local, _ in dogs_at:
        want = 20925.0 * (crowd.THIN + (1 - crowd.THIN) * smooth(*crowd.BELLY_Y, local[:, 1]))
        assert np.allclose(np.array(tex.eval_1(interaction(world))), want, rtol=1e-4)


def test_instances_and_meshes_of_their_own_render_alike(variant_llvm_ad_rgb):
    """The same two dogs placed by instances of one mesh and as meshes of their own
    (where the tangent channel reads the attribute differently): the same image within
    Monte Carlo noise, pixel block by block."""
    imgs = []
    for instanced in (True, False):
        d = crowd_scene(count=2, width=48, height=27, instanced=instanced)
        imgs.append(np.array(mi.render(mi.load_dict(d), spp=256, seed=5), np.float64))
    a, b = (im.reshape(9, 3, 16, 3, 3).mean(axis=(1, 3)) for im in imgs)  # 9x16 blocks
    assert np.abs(a - b).max() < 0.02 * max(a.max(), 1e-3) + 0.004
    # and unlike a coat whose hairs stand up where the dogs' tangent were wrong
    d = crowd_scene(count=2, width=48, height=27)
    d['coat']['tangent'] = [0.0, 0.0, 1.0]
    d['coat']['tangent_space'] = 'local'
    other = np.array(mi.render(mi.load_dict(d), spp=256, seed=5), np.float64)
    c = other.reshape(9, 3, 16, 3, 3).mean(axis=(1, 3))
    assert np.abs(a - c).max() > 3 * np.abs(a - b).max()
