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
    from fakefur_mi.fit import FitOptions, fit
    target = render_target(mi, {})
    t0 = time.perf_counter()
    r = fit(SCENE, target, ['hair_color', 'density', 'exponent'],
            FitOptions(iters=150, spp=4, lr=0.04, progress=False),
            defines=dict(START, res='64'))
    seconds = time.perf_counter() - t0
    got = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
    print(f'recovered in {len(r.losses)} iterations, {seconds:.1f} s: {got}')
    assert np.all(np.abs(got['hair_color'] - TRUE['hair_color']) < 0.02), got
    assert abs(got['density'][0] / TRUE['density'] - 1) < 0.10, got
    assert abs(got['exponent'][0] / TRUE['exponent'] - 1) < 0.10, got
    # converged to the noise floor: the last losses are those of the true parameters
    # (each iteration's loss comes from the half of its samples that the gradient's
    # render does not use: 2 of the 4 spp)
    from fakefur_mi.fit.problem import loss_fn
    from fakefur_mi.scene import load_scene
    truth = load_scene(SCENE, {'res': '64'})
    floor = np.mean([float(np.array(loss_fn(mi.render(truth, spp=2, seed=500 + k),
                                            mi.TensorXf(target.astype(np.float32)))).ravel()[0])
                     for k in range(5)])
    # ... and far below the loss of the start values (the first iteration's loss comes
    # after the global stage, already near the floor)
    start = load_scene(SCENE, dict(START, res='64'))
    first = float(np.array(loss_fn(mi.render(start, spp=2, seed=600),
                                   mi.TensorXf(target.astype(np.float32)))).ravel()[0])
    assert np.mean(r.losses[-10:]) < 1.5 * floor < first, (r.losses[-10:], floor, first)


def test_fits_a_bitmap_hair_colour(variant_llvm_ad_rgb, tmp_path, capfd):
    """A bitmap-textured hair colour: its texels are fitted, and written back. The
    bitmap's texture is a copy of the texels, which a frozen step cannot follow back:
    the fit says once that its steps are traced."""
    import mitsuba as mi
    from fakefur_mi.images import write_exr
    from fakefur_mi.fit import FitOptions, fit, fitted_xml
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
    capfd.readouterr()
    r = fit(scene_path, target, ['hair_color'],
            FitOptions(iters=60, spp=4, lr=0.05, progress=False), defines=defines)
    log = capfd.readouterr()
    assert (log.out + log.err).count('steps are traced, not frozen') == 1, log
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
    (dict(hair_color=(0.2, 0.5, 0.7), ks=0.6, exponent=60.0), (-1, 1, -0.8),
     dict(hair_color=(0.6, 1.0, 1.0), ks=0.2, exponent=180.0)),
    (dict(hair_color=(0.7, 0.4, 0.2), ks=0.4, exponent=150.0), (1, 0.5, -1),
     dict(hair_color=(0.233, 0.133, 0.067), ks=0.133, exponent=50.0)),
]


def report_covers(report, truth, got):
    """{label: (truth, fitted, interval)} where the report's interval misses the truth."""
    missed = {}
    for name, value in got.items():
        for c, (g, t) in enumerate(zip(value, np.ravel(truth[name]))):
            label = f'{name}[{"rgb"[c]}]' if value.size == 3 else name
            iv = report.interval(label, float(g))
            if iv is not None and not iv[0] <= t <= iv[1]:
                missed[label] = (t, float(g), iv)
    return missed


@pytest.mark.parametrize('truth,light,start', RECOVERY, ids=['blue-p60', 'red-p150'])
def test_recovers_on_a_scene_it_was_not_tuned_on(variant_llvm_ad_rgb, other_scene, truth,
                                                  light, start):
    """From start values 3x off, 300 iterations at most: the exponent within 20 % and
    the truth inside every interval the report gives. The sharp red highlight (p = 150)
    pins the coat down: colours within 0.03, ks within 15 %, every parameter determined,
    the exponent to 20 %. Colour and ks may still be named as trading off: both enter
    the multiple-scattering chain's albedo kd C_h + ks (docs/design-notes.md,
    2026-12-24). The blue coat (p = 60) has a flat valley along that trade-off: the
    report must say how far."""
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit
    target = other_target(mi, other_scene, truth, light)
    defines = {k: vec(v) if isinstance(v, tuple) else str(v) for k, v in start.items()}
    defines['light'] = vec([-c for c in light])
    t0 = time.perf_counter()
    r = fit(other_scene, target, ['hair_color', 'ks', 'exponent'],
            FitOptions(iters=300, spp=4, progress=False, report=True), defines=defines)
    got = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
    print(f'{truth}: {got} in {time.perf_counter() - t0:.1f} s, {len(r.losses)} '
          f'iterations; after: {r.after.lines()}')
    assert abs(got['exponent'][0] / truth['exponent'] - 1) < 0.20
    assert report_covers(r.after, truth, got) == {}
    if truth['exponent'] == 150.0:
        assert np.abs(got['hair_color'] - truth['hair_color']).max() < 0.03
        assert abs(got['ks'][0] / truth['ks'] - 1) < 0.15
        # pinned down: every parameter determined, the exponent to 20 %
        assert r.after.undetermined == {}
        assert 3 * r.after.sigma['exponent'] < 0.2


def test_recovers_kd_with_the_colour_known(variant_llvm_ad_rgb, other_scene):
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit
    truth = dict(hair_color=(0.6, 0.5, 0.3), kd=0.35, ks=0.5, exponent=40.0)
    target = other_target(mi, other_scene, truth, (-1, 1, -0.8))
    defines = {'hair_color': vec(truth['hair_color']), 'kd': '0.9', 'ks': '0.167',
               'exponent': '120', 'light': '1, -1, 0.8'}
    r = fit(other_scene, target, ['kd', 'ks', 'exponent'],
            FitOptions(iters=300, spp=4, progress=False), defines=defines)
    got = {name: float(np.asarray(r.values[key]).ravel()[0]) for name, key in r.keys}
    print(got)
    assert abs(got['kd'] / truth['kd'] - 1) < 0.15 and abs(got['ks'] / truth['ks'] - 1) < 0.15
    assert abs(got['exponent'] / truth['exponent'] - 1) < 0.20


def test_warns_when_parameters_trade_off(variant_llvm_ad_rgb, other_scene):
    """kd and the hair colour enter the image only as their product: the report says so."""
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit
    target = other_target(mi, other_scene, dict(hair_color=(0.6, 0.5, 0.3), kd=0.35),
                          (-1, 1, -0.8))
    r = fit(other_scene, target, ['hair_color', 'kd'],
            FitOptions(iters=40, spp=4, progress=False, report=True),
            defines={'light': '1, -1, 0.8'})
    assert [set(names) for names, _ in r.after.trade_offs] == [{'hair_color', 'kd'}]
    assert 'kd' in r.after.weak
    assert any('"hair_color" and "kd" trade off' in w for w in r.after.warnings())


def test_more_views_pin_down_a_weak_exponent(variant_llvm_ad_rgb, other_scene):
    """A broad highlight (p = 12) seen under one light is weakly constrained, and the
    report says so; a second light pins it down: within 20 %, and an interval at least
    three times narrower."""
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit
    truth = dict(hair_color=(0.5, 0.5, 0.3), ks=0.5, exponent=12.0)
    lights = [(0.2, 1, 0.5), (1, 0.5, -1)]
    targets = [other_target(mi, other_scene, truth, l) for l in lights]
    views = [{'light': vec([-c for c in l])} for l in lights]
    start = {'hair_color': '0.167, 0.167, 0.1', 'ks': '0.167', 'exponent': '36'}
    one = fit(other_scene, targets[:1], ['hair_color', 'ks', 'exponent'],
              FitOptions(iters=150, spp=4, progress=False, report=True), defines=start,
              views=views[:1])
    assert 'exponent' in one.after.weak
    assert any('"exponent" is weakly constrained' in w or '"exponent" is not determined' in w
               for w in one.after.warnings())
    two = fit(other_scene, targets, ['hair_color', 'ks', 'exponent'],
              FitOptions(iters=150, spp=4, progress=False, report=True), defines=start,
              views=views)
    got = float(np.asarray(two.values['ball.bsdf.exponent.value']).ravel()[0])
    print(f'one view: {one.after.lines()}; two views: exponent {got:.2f}, '
          f'{two.after.lines()}')
    assert 'exponent' not in two.after.undetermined
    assert two.after.sigma['exponent'] < one.after.sigma['exponent'] / 3
    assert abs(got / truth['exponent'] - 1) < 0.20


def test_fitted_xml_keeps_the_scene(variant_llvm_ad_rgb, other_scene, tmp_path):
    """The fitted scene is the original with values changed: comments, layout and the
    <default>s it fitted (updated, still usable with -D)."""
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit, fitted_xml
    from fakefur_mi.scene import load_scene
    target = other_target(mi, other_scene, dict(ks=0.7), (-1, 1, -0.8), spp=64)
    defines = {'ks': '0.4', 'light': '1, -1, 0.8', 'res': '64'}
    r = fit(other_scene, target, ['ks', 'specular_color'],
            FitOptions(iters=10, spp=2, progress=False), defines=defines)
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


# -- the global stage, the stopping rule, the polish and an honest report --------------

def test_a_frozen_step_equals_a_traced_one(variant_llvm_ad_rgb):
    """The fit's steps replay a frozen recording (dr.freeze) of the renders and their
    backward pass: at new parameter values and seeds, a replayed step's loss and
    gradient equal those of the same step traced anew (float32 round-off), as does the
    frozen primal loss, and the traced step's gradient is AD's through the latents (the
    chain rule of Latent.to_param); so are the report's forward-mode derivatives. Once
    recorded, further steps record nothing new."""
    import mitsuba as mi
    from fakefur_mi.fit.problem import Problem
    from fakefur_mi.scene import load_scene
    target = render_target(mi, {}, spp=64, res=16)
    names = ['hair_color', 'density', 'exponent']
    frozen, traced = (Problem([load_scene(SCENE, dict(START, res='16'))], [target], names)
                      for _ in range(2))
    traced.traced = True
    rng = np.random.default_rng(3)
    for step in range(3):
        # the latents a step would be at: moved by a random step from the start
        at = [{lat.key: type(lat.init)(np.asarray(lat.init) + 0.2 * rng.normal(
            size=np.asarray(lat.init).shape)) for lat in p.latents} for p in (frozen, traced)]
        at[1] = {k: type(v)(np.asarray(at[0][k])) for k, v in at[1].items()}
        (la, ga), (lb, gb) = (p.gradient(v, 4, 40 + step) for p, v in zip((frozen, traced), at))
        assert abs(float(np.asarray(la).ravel()[0]) / float(np.asarray(lb).ravel()[0]) - 1) \
            < 1e-5, step
        for k in ga:
            a, b = np.asarray(ga[k], np.float64), np.asarray(gb[k], np.float64)
            assert np.allclose(a, b, rtol=1e-4, atol=1e-6 * np.abs(b).max()), (step, k, a, b)
        assert abs(frozen.primal_loss(2, 90 + step) / traced.primal_loss(2, 90 + step) - 1) \
            < 1e-5, step
        # ... and the traced step's gradient is AD's through the latents themselves
        import drjit as dr
        direct = {k: type(v)(np.asarray(v)) for k, v in at[1].items()}
        for v in direct.values():
            dr.enable_grad(v)
        traced.apply(direct)
        dr.backward(traced.decorrelated(4, 40 + step)[1])
        for k in gb:
            want = np.asarray(dr.grad(direct[k]), np.float64)
            assert np.allclose(np.asarray(gb[k], np.float64), want, rtol=1e-4,
                               atol=1e-6 * np.abs(want).max()), (step, k)
        # the report's forward-mode derivatives, frozen, traced and through the latents
        tangent = {k: type(v)(rng.normal(size=np.asarray(v).shape)) for k, v in at[1].items()}
        ja, jb = (p.derivatives(at[1], tangent, 2, 70 + step) for p in (frozen, traced))
        direct = {k: type(v)(np.asarray(v)) for k, v in at[1].items()}
        for k, v in direct.items():
            dr.enable_grad(v)
            dr.set_grad(v, tangent[k])
        traced.apply(direct)
        img = mi.render(traced.views[0][0], traced.views[0][1], seed=70 + step, spp=2)
        dr.forward_to(img)
        want = np.asarray(dr.grad(img), np.float64)
        for got in (ja[0], jb[0]):
            assert np.abs(got - want).max() < 1e-4 * np.abs(want).max(), step
        if step == 1:   # the first call records, the second makes its changed literals
            recordings = {k: f.n_recordings for k, f in frozen.frozen.items()}   # opaque
    assert not frozen.traced and len(frozen.frozen) == 3
    assert {k: f.n_recordings for k, f in frozen.frozen.items()} == recordings


def test_a_fit_still_moving_goes_on_past_its_iterations(variant_llvm_ad_rgb):
    """20 slow iterations (lr 0.01) from start values 2.7-3.3x off are not enough: the
    polish's step still moves the fit by more than POLISH_CONVERGED sigma, so the fit
    goes on past --iters, a round at a time, and never beyond the ceiling of
    EXTEND_MAX x iters more (issue 41, item 3)."""
    import mitsuba as mi
    from fakefur_mi import fit as F
    from fakefur_mi.fit import loop, polish
    target = render_target(mi, {}, spp=128, res=32)
    r = F.fit(SCENE, target, ['hair_color', 'density', 'exponent'],
              F.FitOptions(iters=20, spp=4, lr=0.01, progress=False, report=True,
                           global_search=False),
              defines=dict(START, res='32'))
    print(len(r.losses), r.extended, r.rounds, r.polished.moved, r.after.lines())
    assert r.extended > 0 and len(r.losses) == 20 + r.extended
    assert r.extended <= 20 * polish.EXTEND_MAX
    # it ends arrived, or at the ceiling with the intervals of what still moved widened
    assert r.converged or r.extended + loop.PLATEAU_WINDOW > 20 * polish.EXTEND_MAX or \
        r.rounds >= polish.MAX_ROUNDS


def test_an_interval_still_moving_is_widened_by_its_last_step():
    """A label still moving at the ceiling gets its 3-sigma interval widened by the m
    sigma its last step moved (value +- (3 + m) sigma; a factor exp of that for a log
    parameter), and its line says so; "not determined" stays for what has no interval."""
    from fakefur_mi.fit import Report
    rep = Report({'ks': 0.01, 'exponent': 0.05, 'kd': 0.02}, [], [],
                 {'ks': 'unit', 'exponent': 'log', 'kd': 'unit'}, 10,
                 undetermined={'kd': 'the loss is flat along it'},
                 moving={'ks': 4.0, 'exponent': 5.0})
    assert np.allclose(rep.interval('ks', 0.5), (0.5 - 0.07, 0.5 + 0.07))
    assert np.allclose(rep.interval('exponent', 40.0), (40 * np.exp(-0.4), 40 * np.exp(0.4)))
    assert rep.interval('kd', 0.3) is None
    lines = '\n'.join(rep.lines())
    assert 'ks: +-0.07 (3 sigma and the 4 sigma its last step moved' in lines
    assert 'kd: not determined by the target' in lines


def test_the_stopping_rule_tells_a_falling_loss_from_a_flat_one():
    """_plateau on synthetic losses: noise alone (the loss has stopped) is called a
    plateau at its one-sided 2-sigma rate (~97.7 %); a loss that still falls by 5
    standard errors of the two windows' difference per window almost never is."""
    from fakefur_mi.fit.loop import plateau
    rng = np.random.default_rng(3)
    w, trials = 12, 400
    flat = [plateau(list(1.0 + 0.05 * rng.standard_normal(2 * w)), w) for _ in range(trials)]
    se = 0.05 * np.sqrt(2.0 / w)
    slope = 5 * se / w  # per iteration: 5 standard errors from one window to the next
    falling = [plateau(list(1.0 - slope * np.arange(2 * w) + 0.05 * rng.standard_normal(2 * w)),
                        w) for _ in range(trials)]
    assert np.mean(flat) > 0.95, np.mean(flat)
    assert np.mean(falling) < 0.05, np.mean(falling)
    assert not plateau([1.0] * (2 * w - 1), w)  # too few losses to tell


def test_the_global_stage_spreads_its_starts_on_a_log_scale():
    from types import SimpleNamespace
    from fakefur_mi.fit.global_stage import GLOBAL_STARTS, GLOBAL_STEP, log_grid
    p = SimpleNamespace(kind='log', init=np.log(np.float32(20.0)), name='exponent')
    c = SimpleNamespace(kind='unit', init=np.float32(0.5), name='ks')
    logs, grid = log_grid(SimpleNamespace(latents=[c, p]))
    assert logs == [p]
    factors = sorted(np.exp(g[0]) for g in grid)
    assert np.allclose(factors, [GLOBAL_STEP ** k for k in range(-2, 3)])  # 20/9 .. 180
    d = SimpleNamespace(kind='log', init=np.float32(0.0), name='density')
    logs, grid = log_grid(SimpleNamespace(latents=[p, d]))
    assert len(grid) <= GLOBAL_STARTS and (0.0, 0.0) in grid  # the start is among them
    assert {np.sign(g[0]) for g in grid} == {-1.0, 0.0, 1.0}
    assert log_grid(SimpleNamespace(latents=[c]))[1] == []


def test_the_global_stage_reaches_a_highlight_from_its_wrong_side(variant_llvm_ad_rgb):
    """The issue's first scene: a furred sphere under a key light and a blue ambient,
    exponent 60 fitted from 20 (where a local fit stopped at 17). The global stage's
    starts span 20/9 .. 180 and the best goes on: the exponent ends within 20 %, and the
    colour within its reported interval."""
    import mitsuba as mi
    import calibration as C
    from fakefur_mi.fit import FitOptions, fit
    truth = {'hair_color': (0.15, 0.45, 0.3), 'ks': 0.3, 'exponent': 60.0}
    folder, paths = C.temporary_scenes()
    with folder:
        path = paths['ball']
        target = C.render(mi, path, truth, 256, 21)
        r = fit(path, target, list(C.PARAMS),
                FitOptions(iters=80, spp=16, seed=21, progress=False, report=True),
                defines=C.defines_of(C.START))
    got = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
    print(got, r.after.lines(), [(s['start'], s['loss']) for s in r.stage.starts])
    assert r.stage is not None and len(r.stage.starts) == 5
    assert abs(got['exponent'][0] / 60 - 1) < 0.2, got
    for c in range(3):
        iv = r.after.interval(f'hair_color[{"rgb"[c]}]', float(got['hair_color'][c]))
        assert iv is not None and iv[0] <= truth['hair_color'][c] <= iv[1], (c, iv)


def test_report_intervals_cover_the_truth(variant_llvm_ad_rgb):
    """The calibration test: random coats (tests/calibration.py: hair colour, ks and
    exponent drawn from params.py's ranges) on the sphere, a scene the fit was not tuned
    on; every (parameter, fit) pair that the report gives an interval for has the truth
    inside it (>= 95 %), and the report gives one for at least 70 % of the pairs whose
    coat is off the model's albedo clip: a fit still moving when its iterations run out
    goes on, or gives its interval widened (issue 41, item 3). One scene at 32x32 (its
    64x64 and the cow, seven coats, took 4 min): benchmarks/fit_calibration.py has
    sixteen coats at full size."""
    import mitsuba as mi
    import calibration as C
    folder, paths = C.temporary_scenes()
    records = []
    with folder:
        rng = np.random.default_rng(7)
        for k in range(6):
            records.append(C.calibrate_one(mi, paths['ball'], C.draw_truth(rng),
                                           seed=31 * k + 7, iters=80,
                                           extra={'width': '32', 'height': '32'}))
    determined, covered, undetermined = C.coverage(records)
    for rec in records:
        print(rec['clipped'], rec['iterations'], rec['seconds'],
              {label: (round(r['truth'], 3), round(r['fitted'], 3), r['covered'], r['why'])
               for label, r in rec['rows'].items()})
    assert covered >= 0.95 * determined, (covered, determined)
    free = C.coverage([rec for rec in records if not rec['clipped']])
    assert free[0] >= 0.7 * (free[0] + free[2]), free


def test_a_parameter_the_image_does_not_see_is_not_determined(variant_llvm_ad_rgb,
                                                               other_scene):
    """With ks = 0 the highlight's colour changes nothing: the report gives it no
    interval but says so (and the CLI's warning names it)."""
    import mitsuba as mi
    from fakefur_mi.fit import FitOptions, fit
    target = other_target(mi, other_scene, dict(ks=0.0), (-1, 1, -0.8), spp=64)
    r = fit(other_scene, target, ['hair_color', 'specular_color'],
            FitOptions(iters=20, spp=8, progress=False, report=True),
            defines={'ks': '0', 'light': '1, -1, 0.8'})
    assert 'specular_color' in r.after.undetermined
    assert r.after.interval('specular_color', 1.0) is None
    assert all(f'hair_color[{c}]' not in r.after.undetermined for c in 'rgb')
    assert any('"specular_color" is not determined' in w for w in r.after.warnings())
    assert 'specular_color: not determined by the target' in '\n'.join(r.after.lines())


def test_views_of_a_scene_with_an_unnamed_shape(variant_llvm_ad_rgb, tmp_path):
    """Two views (two lights) of a scene whose fakefur sphere has no id: its key holds an
    address that differs between the views' loads; the fit matches them by position."""
    import mitsuba as mi
    import calibration as C
    from fakefur_mi.fit import FitOptions, fit
    folder, paths = C.temporary_scenes()
    with folder:
        path = paths['ball']
        lights = ({'width': '32', 'height': '32'},
                  {'width': '32', 'height': '32', 'light': '-1, 0.8, -0.7'})
        truth = dict(C.START, ks=0.3)
        targets = [C.render(mi, path, truth, 64, 3, extra) for extra in lights]
        r = fit(path, targets, ['ks'],
                FitOptions(iters=30, spp=8, progress=False, global_search=False),
                views=list(lights), defines=C.defines_of(C.START))
    (name, key), = r.keys
    assert abs(float(np.asarray(r.values[key]).ravel()[0]) - 0.3) < 0.05
