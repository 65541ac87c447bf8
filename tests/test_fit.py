"""Fitting fakefur parameters by differentiable rendering (fakefur_mi.fit, fakefur fit)."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, 'scenes', 'fit_sphere.xml')
TRUE = {'hair_color': (0.6, 0.3, 0.15), 'density': 4.0, 'exponent': 40.0}
START = {'hair_color': '0.3, 0.3, 0.3', 'density': '1.5', 'exponent': '12'}


def render_target(mi, defines, spp=512, res=64):
    from fakefur_mi.scene import load_scene
    scene = load_scene(SCENE, dict(defines, res=str(res)))
    return np.array(mi.render(scene, spp=spp, seed=77))[..., :3]


def test_recovers_known_parameters(variant_llvm_ad_rgb):
    """From wrong hair colour, density and exponent back to the true ones."""
    import mitsuba as mi
    from fakefur_mi.fit import fit
    target = render_target(mi, {})
    t0 = time.perf_counter()
    r = fit(SCENE, target, ['hair_color', 'density', 'exponent'], iters=150, spp=4,
            lr=0.04, defines=dict(START, res='64'), progress=False)
    seconds = time.perf_counter() - t0
    got = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
    print(f'recovered in {len(r.losses)} iterations, {seconds:.1f} s: {got}')
    assert np.all(np.abs(got['hair_color'] - TRUE['hair_color']) < 0.02), got
    assert abs(got['density'][0] / TRUE['density'] - 1) < 0.10, got
    assert abs(got['exponent'][0] / TRUE['exponent'] - 1) < 0.10, got
    assert r.losses[-1] < 0.2 * r.losses[0]


def test_fits_a_bitmap_hair_colour(variant_llvm_ad_rgb, tmp_path):
    """A bitmap-textured hair colour: its texels are fitted, and written back."""
    import mitsuba as mi
    from fakefur_mi.images import write_exr
    from fakefur_mi.fit import fit, fitted_xml
    truth = np.zeros((2, 2, 3), np.float32)
    truth[0, :] = (0.7, 0.3, 0.1)  # rows: the upper and the lower half of the sphere
    truth[1, :] = (0.2, 0.3, 0.6)
    write_exr(str(tmp_path / 'truth.exr'), truth, {})
    write_exr(str(tmp_path / 'start.exr'), np.full((2, 2, 3), 0.4, np.float32), {})
    xml = open(SCENE).read().replace(
        '<rgb name="hair_color" value="$hair_color"/>',
        '<texture type="bitmap" name="hair_color"><string name="filename" value="$map"/>'
        '<string name="filter_type" value="nearest"/><boolean name="raw" value="true"/>'
        '</texture>')
    scene_path = str(tmp_path / 'map.xml')
    open(scene_path, 'w').write(xml)
    from fakefur_mi.scene import load_scene
    target = np.array(mi.render(load_scene(scene_path, {'map': str(tmp_path / 'truth.exr'),
                                                        'res': '48', 'density': '20'}),
                                spp=256, seed=5))[..., :3]
    defines = {'map': str(tmp_path / 'start.exr'), 'res': '48', 'density': '20'}
    r = fit(scene_path, target, ['hair_color'], iters=60, spp=4, lr=0.05, defines=defines,
            progress=False)
    (name, key), = r.keys
    assert key.endswith('.data')
    texels = np.asarray(r.values[key]).reshape(2, 2, 3)
    # the camera sees the u > 0.5 column of the map (both rows); the other is behind
    assert np.abs(texels[:, 1] - truth[:, 1]).max() < 0.05, texels
    assert np.all(texels[:, 0] == np.float32(0.4))  # unseen texels keep their start
    fitted_xml(r, str(tmp_path / 'fitted.xml'), defines)
    p = mi.traverse(load_scene(str(tmp_path / 'fitted.xml'), {}))
    written = np.array(p['ball.bsdf.hair_color.data']).reshape(2, 2, 3)
    assert np.allclose(written, texels, atol=1e-6)  # the fitted map is the scene's now


def fakefur(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_fit_command(tmp_path):
    """fakefur fit writes a fitted scene that loads and renders what it fitted."""
    from fakefur_mi.images import write_exr
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi  # noqa: F401
    target = render_target(mi, {'density': '6'}, spp=256, res=32)
    write_exr(str(tmp_path / 't.exr'), target.astype(np.float32), {})
    out = tmp_path / 'fitted.xml'
    r = fakefur('fit', SCENE, str(tmp_path / 't.exr'), '--params', 'density', '--iters', '60',
                '--spp', '4', '-D', 'res=32', '-D', 'density=2', '-o', str(out))
    assert r.returncode == 0, r.stderr
    assert 'fakefur: density = ' in r.stderr and (tmp_path / 'fitted.png').exists()
    p = mi.traverse(mi.load_file(str(out)))
    assert abs(p['ball.bsdf.density.value'][0] / 6 - 1) < 0.15


BAD = [
    (['{scene}', '{target_small}', '--params', 'density'], 'target is 16x16 but the scene'),
    (['{scene}', '{target_gray}', '--params', 'density'], 'is a L PNG; it needs RGB'),
    (['{scene}', '{target}', '--params', 'densty'], 'unknown fakefur parameter "densty"'),
    (['{scene}', '{target}', '--params', 'hair_count'], '"hair_count" is not differentiable'),
    (['{scene}', '{target}', '--params', 'density', '--variant', 'scalar_rgb'],
     'fitting needs an AD variant'),
    (['{scene}', 'nothere.exr', '--params', 'density'], 'argument target: "nothere.exr" does not exist'),
]


@pytest.mark.parametrize('args,message', BAD, ids=[str(i) for i in range(len(BAD))])
def test_fit_bad_input(tmp_path, args, message):
    from PIL import Image
    Image.fromarray(np.zeros((16, 16, 3), np.uint8)).save(tmp_path / 'small.png')
    Image.fromarray(np.zeros((32, 32), np.uint8)).save(tmp_path / 'gray.png')
    Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(tmp_path / 'ok.png')
    subs = {'{scene}': SCENE, '{target_small}': str(tmp_path / 'small.png'),
            '{target_gray}': str(tmp_path / 'gray.png'), '{target}': str(tmp_path / 'ok.png')}
    r = fakefur('fit', *[subs.get(a, a) for a in args], '-D', 'res=32', '--iters', '1',
                cwd=tmp_path)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    assert message in lines[-1], r.stderr
    assert not (tmp_path / 'renders').exists()
