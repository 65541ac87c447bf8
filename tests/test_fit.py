"""Fitting fakefur parameters by differentiable rendering (fakefur_mi.fit, fakefur fit)."""

import os
import re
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
    # converged to the noise floor: the last losses are those of the true parameters
    from fakefur_mi.fit import loss_fn
    from fakefur_mi.scene import load_scene
    truth = load_scene(SCENE, {'res': '64'})
    floor = np.mean([float(np.array(loss_fn(mi.render(truth, spp=4, seed=500 + k),
                                            mi.TensorXf(target.astype(np.float32)))).ravel()[0])
                     for k in range(5)])
    assert np.mean(r.losses[-10:]) < 1.5 * floor < r.losses[0], (r.losses[-10:], floor)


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


# -- a fit one can trust ---------------------------------------------------------------

OTHER = '''<?xml version="1.0" encoding="utf-8"?>
<!-- a sphere scene the fit was not tuned on: its own colours, coat and lights -->
<scene version="3.0.0">
    <default name="hair_color" value="0.5, 0.5, 0.5"/>
    <default name="kd" value="0.5"/>
    <default name="ks" value="0.5"/>
    <default name="exponent" value="20"/>
    <default name="light" value="-1, 1, -0.8"/>
    <default name="res" value="64"/>
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0, -4.5, 0" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>
    <shape type="sphere" id="ball">
        <!-- the coat -->
        <bsdf type="fakefur">
            <rgb name="hair_color" value="$hair_color"/>
            <rgb name="skin_color" value="0.8, 0.6, 0.55"/>
            <float name="density" value="8"/>
            <float name="kd" value="$kd"/>
            <float name="ks" value="$ks"/>
            <float name="exponent" value="$exponent"/>
            <vector name="tangent" value="0.3, 1, 0.6"/>
        </bsdf>
    </shape>
    <emitter type="directional">
        <vector name="direction" value="$light"/>
        <rgb name="irradiance" value="3"/>
    </emitter>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>
'''


def vec(v):
    return ', '.join(f'{x:g}' for x in v)


@pytest.fixture
def other_scene(tmp_path):
    path = tmp_path / 'other.xml'
    path.write_text(OTHER)
    return str(path)


def other_target(mi, path, truth, light, spp=512):
    from fakefur_mi.scene import load_scene
    d = {k: vec(v) if isinstance(v, tuple) else str(v) for k, v in truth.items()}
    d['light'] = vec([-c for c in light])
    return np.array(mi.render(load_scene(path, d), spp=spp, seed=9))[..., :3]


RECOVERY = [
    # true values, light (where it comes from), start values (3x off)
    pytest.param(dict(hair_color=(0.2, 0.5, 0.7), ks=0.6, exponent=60.0), (-1, 1, -0.8),
                 dict(hair_color=(0.6, 1.0, 1.0), ks=0.2, exponent=180.0),
                 marks=pytest.mark.xfail(strict=True, reason=(
                     'since the multiple-scattering chain (2026-12-23) this fit ends at '
                     'hair colour (0.253, 0.554, 0.754) for (0.2, 0.5, 0.7), +0.053 on '
                     'every channel, against 0.03; not yet diagnosed: the fit issue (33) '
                     'takes it'))),
    (dict(hair_color=(0.7, 0.4, 0.2), ks=0.4, exponent=150.0), (1, 0.5, -1),
     dict(hair_color=(0.233, 0.133, 0.067), ks=0.133, exponent=50.0)),
]


@pytest.mark.parametrize('truth,light,start', RECOVERY, ids=['blue-p60', 'red-p150'])
def test_recovers_on_a_scene_it_was_not_tuned_on(variant_llvm_ad_rgb, other_scene, truth,
                                                  light, start):
    """From start values 3x off, in 300 iterations: colours within 0.03, ks within 15 %,
    the exponent within 20 %; and the report says so (no weak parameter)."""
    import mitsuba as mi
    from fakefur_mi.fit import fit
    target = other_target(mi, other_scene, truth, light)
    defines = {k: vec(v) if isinstance(v, tuple) else str(v) for k, v in start.items()}
    defines['light'] = vec([-c for c in light])
    t0 = time.perf_counter()
    r = fit(other_scene, target, ['hair_color', 'ks', 'exponent'], iters=300, spp=4,
            defines=defines, progress=False, report=True)
    got = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
    print(f'{truth}: {got} in {time.perf_counter() - t0:.1f} s; after: {r.after.lines()}')
    assert np.abs(got['hair_color'] - truth['hair_color']).max() < 0.03
    assert abs(got['ks'][0] / truth['ks'] - 1) < 0.15
    assert abs(got['exponent'][0] / truth['exponent'] - 1) < 0.20
    assert r.after.weak == [] and r.after.trade_offs == []
    assert r.before.sigma['exponent'] > r.after.sigma['exponent']


def test_recovers_kd_with_the_colour_known(variant_llvm_ad_rgb, other_scene):
    import mitsuba as mi
    from fakefur_mi.fit import fit
    truth = dict(hair_color=(0.6, 0.5, 0.3), kd=0.35, ks=0.5, exponent=40.0)
    target = other_target(mi, other_scene, truth, (-1, 1, -0.8))
    defines = {'hair_color': vec(truth['hair_color']), 'kd': '0.9', 'ks': '0.167',
               'exponent': '120', 'light': '1, -1, 0.8'}
    r = fit(other_scene, target, ['kd', 'ks', 'exponent'], iters=300, spp=4,
            defines=defines, progress=False)
    got = {name: float(np.asarray(r.values[key]).ravel()[0]) for name, key in r.keys}
    print(got)
    assert abs(got['kd'] / truth['kd'] - 1) < 0.15 and abs(got['ks'] / truth['ks'] - 1) < 0.15
    assert abs(got['exponent'] / truth['exponent'] - 1) < 0.20


def test_warns_when_parameters_trade_off(variant_llvm_ad_rgb, other_scene):
    """kd and the hair colour enter the image only as their product: the report says so."""
    import mitsuba as mi
    from fakefur_mi.fit import fit
    target = other_target(mi, other_scene, dict(hair_color=(0.6, 0.5, 0.3), kd=0.35),
                          (-1, 1, -0.8))
    r = fit(other_scene, target, ['hair_color', 'kd'], iters=40, spp=4,
            defines={'light': '1, -1, 0.8'}, progress=False, report=True)
    assert [set(names) for names, _ in r.after.trade_offs] == [{'hair_color', 'kd'}]
    assert 'kd' in r.after.weak
    assert any('"hair_color" and "kd" trade off' in w for w in r.after.warnings())


def test_more_views_pin_down_a_weak_exponent(variant_llvm_ad_rgb, other_scene):
    """A broad highlight (p = 12) seen under one light is weakly constrained, and the
    report says so; a second light pins it down (within 20 %)."""
    import mitsuba as mi
    from fakefur_mi.fit import fit
    truth = dict(hair_color=(0.5, 0.5, 0.3), ks=0.5, exponent=12.0)
    lights = [(0.2, 1, 0.5), (1, 0.5, -1)]
    targets = [other_target(mi, other_scene, truth, l) for l in lights]
    views = [{'light': vec([-c for c in l])} for l in lights]
    start = {'hair_color': '0.167, 0.167, 0.1', 'ks': '0.167', 'exponent': '36'}
    one = fit(other_scene, targets[:1], ['hair_color', 'ks', 'exponent'], iters=200, spp=4,
              defines=start, views=views[:1], progress=False, report=True)
    assert 'exponent' in one.after.weak
    assert any('"exponent" is weakly constrained' in w for w in one.after.warnings())
    two = fit(other_scene, targets, ['hair_color', 'ks', 'exponent'], iters=200, spp=4,
              defines=start, views=views, progress=False, report=True)
    got = float(np.asarray(two.values['ball.bsdf.exponent.value']).ravel()[0])
    print(f'one view: {one.after.lines()}; two views: exponent {got:.2f}, '
          f'{two.after.lines()}')
    assert 'exponent' not in two.after.weak
    assert abs(got / truth['exponent'] - 1) < 0.20


def test_fitted_xml_keeps_the_scene(variant_llvm_ad_rgb, other_scene, tmp_path):
    """The fitted scene is the original with values changed: comments, layout and the
    <default>s it fitted (updated, still usable with -D)."""
    import mitsuba as mi
    from fakefur_mi.fit import fit, fitted_xml
    from fakefur_mi.scene import load_scene
    target = other_target(mi, other_scene, dict(ks=0.7), (-1, 1, -0.8), spp=64)
    defines = {'ks': '0.4', 'light': '1, -1, 0.8', 'res': '64'}
    r = fit(other_scene, target, ['ks', 'specular_color'], iters=10, spp=2, defines=defines,
            progress=False)
    out = tmp_path / 'fitted.xml'
    fitted_xml(r, str(out), defines)
    import difflib
    before, after = OTHER.splitlines(), out.read_text().splitlines()
    diff = list(difflib.ndiff(before, after))
    removed = [l[2:] for l in diff if l.startswith('- ')]
    added = [l[2:] for l in diff if l.startswith('+ ')]
    assert after[:2] == before[:2] and '        <!-- the coat -->' in after  # comments kept
    # ks: its default took the fitted value; light: the define the fit ran with;
    # specular_color (not in the scene): one new line in the BSDF, indented like the rest
    assert [l.split('"')[1] for l in removed] == ['ks', 'light']
    assert [l.split('"')[1] for l in added] == ['ks', 'light', 'specular_color']
    assert added[2].startswith(' ' * 12 + '<float name="specular_color"')
    assert after.index(added[2]) == after.index('        </bsdf>') - 1
    fitted_ks = float(np.asarray(r.values['ball.bsdf.ks.value']).ravel()[0])
    p = mi.traverse(load_scene(str(out), {}))
    assert abs(p['ball.bsdf.ks.value'][0] - fitted_ks) < 1e-4
    p = mi.traverse(load_scene(str(out), {'ks': '0.2'}))  # -D still reaches it
    assert abs(p['ball.bsdf.ks.value'][0] - 0.2) < 1e-6


def test_fit_command_checks_outputs_first(tmp_path):
    from PIL import Image
    Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(tmp_path / 'ok.png')
    r = fakefur('fit', SCENE, str(tmp_path / 'ok.png'), '--params', 'density', '-o',
                '/proc/fakefur/f.xml')
    assert r.returncode == 2 and 'cannot write "/proc/fakefur/f.xml"' in r.stderr
    assert 'using variant' not in r.stderr and 'fit loss' not in r.stderr


def test_fit_ctrl_c_writes_the_parameters_so_far(tmp_path):
    import signal
    from fakefur_mi.images import write_exr
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi  # noqa: F401
    target = render_target(mi, {'density': '6'}, spp=64, res=32)
    write_exr(str(tmp_path / 't.exr'), target.astype(np.float32), {})
    out = tmp_path / 'fitted.xml'
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen([sys.executable, '-m', 'fakefur_mi.cli', 'fit', SCENE,
                          str(tmp_path / 't.exr'), '--params', 'density', '--iters', '100000',
                          '--spp', '2', '-D', 'res=32', '-D', 'density=2', '--no-report',
                          '-o', str(out)], env=env, stderr=subprocess.PIPE, text=True)
    seen = ''
    t0 = time.time()
    while not re.search(r' [1-9]\d/100000 ', seen) and time.time() - t0 < 120:
        seen += p.stderr.read(1)
    p.send_signal(signal.SIGINT)
    rest = p.communicate(timeout=120)[1]
    assert p.returncode == 130, seen + rest
    assert 'interrupted after' in rest and 'Traceback' not in rest
    assert out.exists() and (tmp_path / 'fitted.png').exists()
    import mitsuba as mi
    v = mi.traverse(mi.load_file(str(out)))['ball.bsdf.density.value'][0]
    assert v != 2.0  # it moved from the start
