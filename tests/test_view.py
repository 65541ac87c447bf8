"""``fakefur view`` without a browser: controls, checks, updates, the saved look.

The page itself is tested in a real browser in tests/test_view_browser.py.
"""

import os
import stat
import xml.etree.ElementTree as ET

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from fakefur_mi.images import read_exr
from fakefur_mi.params import COLOR_PARAMS, FLOAT_PARAMS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
XML = os.path.join(ROOT, 'scenes', 'dachshund_fig4.xml')
PY = os.path.join(ROOT, 'scenes', 'dachshund_fig4.py')
RES = (64, 32)


@pytest.fixture
def view(variant_llvm_ad_rgb):
    from fakefur_mi.viewer import View
    return View(XML, res=RES, spp=4)


def specs(v):
    return {c['id']: c for c in v.specs()}


def test_a_control_for_every_fakefur_parameter(view):
    """Every float and colour parameter the BSDF has, hair_count and the two kernel
    switches; log sliders for density, hair area and exponent; light and render."""
    s = specs(view)
    have = {k[len('dog.bsdf.'):] for k in s if k.startswith('dog.bsdf.')}
    floats = {n for n in FLOAT_PARAMS if n not in ('length', 'radius_base', 'radius_tip',
                                                    'lift', 'spread')}  # not in this scene
    assert have == set(COLOR_PARAMS) | floats | {'hair_count', 'multiple_scattering',
                                                  'tangent_space'}
    for name in ('density', 'hair_area', 'exponent'):
        assert s[f'dog.bsdf.{name}']['kind'] == 'log'
    for c in s.values():
        if 'min' in c and c['kind'] != 'vector':
            assert c['min'] <= c['value'] <= c['max'], c
    assert s['dog.bsdf.hair_color']['kind'] == 'color'
    assert s['dog.bsdf.hair_color']['value'] == '#d19275'   # Figure 4's sRGB (209, 146, 117)
    assert s['dog.bsdf.density']['value'] == 20
    assert {'key.azimuth', 'key.elevation', 'key.strength', 'ambient.strength',
            'render.spp', 'render.width', 'render.height'} <= set(s)
    # the key light comes from world (-1, 1, -1): azimuth -135, elevation 35.26 degrees
    assert s['key.azimuth']['value'] == pytest.approx(-135, abs=1e-3)
    assert s['key.elevation']['value'] == pytest.approx(np.degrees(np.arcsin(1 / np.sqrt(3))),
                                                        abs=1e-3)


def test_a_log_slider_reaches_past_the_scenes_value(variant_llvm_ad_rgb):
    """At a real coat's density (20925, benchmarks/real_coat.py) the density slider ran
    from 0.01 to exactly the scene's value: it could not raise it. A log slider reaches
    a factor LOG_REACH either side of the scene's value, and no slider leaves the
    parameter's range in params.py."""
    from fakefur_mi.viewer import LOG_REACH, View
    s = specs(View(XML, defines={'density': '20925'}, res=RES, spp=4))
    d = s['dog.bsdf.density']
    assert d['value'] == 20925 and d['max'] >= LOG_REACH * 20925 and d['min'] <= 209.25
    for name, par in FLOAT_PARAMS.items():
        c = s.get(f'dog.bsdf.{name}')
        if c is not None:
            assert (par.lo is None or c['min'] >= par.lo) and \
                (par.hi is None or c['max'] <= par.hi), (name, c)


@pytest.mark.parametrize('values, words', [
    ({'dog.bsdf.shadow': 1.5}, ['"shadow"', '[0, 1]', '1.5']),
    ({'dog.bsdf.density': -1.0}, ['"density"', '>= 0', '-1']),
    ({'dog.bsdf.density': float('nan')}, ['"density"', 'finite', 'nan']),
    ({'dog.bsdf.kd': float('inf')}, ['"kd"', 'finite']),
    ({'dog.bsdf.kd': 'high'}, ['"kd"', 'number', "'high'"]),
    ({'dog.bsdf.kd': True}, ['"kd"', 'number']),
    ({'dog.bsdf.densty': 3.0}, ['unknown control', '"dog.bsdf.densty"',
                                'did you mean "dog.bsdf.density"']),
    ({'dog.bsdf.hair_count': 0.5}, ['"hair_count"', '0.5']),
    ({'dog.bsdf.hair_color': 'red'}, ['"hair_color"', '#rrggbb', "'red'"]),
    ({'dog.bsdf.hair_color': [1, -1, 0]}, ['"hair_color"', '>= 0']),
    ({'dog.bsdf.surface_cos_min': 0.5}, ['"surface_cos_min"', '<=', '"surface_cos_max"']),
    ({'dog.bsdf.tangent_space': 'polar'}, ['"tangent_space"', 'local, world, comb']),
    ({'dog.bsdf.multiple_scattering': 'yes'}, ['"multiple_scattering"', 'true or false']),
    ({'render.width': 100000}, ['"width"', '[16, 2048]', '100000']),
    ({'render.spp': 0}, ['"spp"', '0']),
    ({'key.elevation': 100.0}, ['"elevation"', '"key"', '[-90.0, 90.0]', '100']),
    ({'key.strength': -2.0}, ['"strength"', '"key"', '>= 0']),
    ({}, ['expected values']),
])
def test_bad_values_are_refused_with_a_line_that_names_them(view, values, words):
    from fakefur_mi.viewer import ViewError
    before = dict(view.values), specs(view)
    with pytest.raises(ViewError) as e:
        view.set(values)
    message = str(e.value)
    assert '\n' not in message
    for w in words:
        assert w in message, message
    assert (dict(view.values), specs(view)) == before  # nothing changed


def test_bad_camera_moves_are_refused(view):
    from fakefur_mi.viewer import ViewError
    for kwargs in ({'orbit': (float('nan'), 0)}, {'pan': ('a', 0)}, {'zoom': 0.0},
                   {'zoom': 1e9}):
        with pytest.raises(ViewError):
            view.move(**kwargs)
    assert view.camera_to_world is None


def test_changes_compile_no_kernel_and_change_the_image(view):
    """Parameters, camera and light go through mi.traverse + update(): after the first
    frame, no kernel is compiled (Dr.Jit's kernel history), and each change shows."""
    view.render_frame()
    first = view.image()
    changes = [lambda: view.set({'dog.bsdf.density': 3.0}),
               lambda: view.set({'dog.bsdf.hair_color': '#3060ff', 'dog.bsdf.shadow': 0.2}),
               lambda: view.set({'dog.bsdf.hair_count': 1}),
               lambda: view.set({'key.azimuth': 40.0, 'key.strength': 3.0}),
               lambda: view.set({'ambient.strength': 0.05}),
               lambda: view.move(orbit=(25, -8)),
               lambda: view.move(pan=(4, 2), zoom=0.8)]
    images = []
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clear
        for change in changes:
            change()
            assert view.spp == 0  # the image restarts
            view.render_frame()
            images.append(view.image())
        history = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    compiled = [h for h in history if h['type'] == dr.KernelType.JIT and not h['cache_hit']]
    assert not compiled, f'{len(compiled)} kernels compiled by a change'
    diffs = [float(np.abs(after - before).mean())
             for before, after in zip([first] + images, images)]
    assert min(diffs) > 1e-3, diffs


def changed_value(control, k=0):
    """A value of ``control`` other than its own, inside its range (k = 0 or 1: two
    different ones, for the parameter controls)."""
    if control.kind == 'color':
        return ('#3060ff', '#c02010')[k]
    if control.kind == 'bool':
        return not control.value
    if control.kind == 'choice':
        return next(o for o in control.spec()['options'] if o != control.value)
    if control.kind == 'vector':
        return ([0.3, 0.2, 0.9], [-0.2, 0.4, 0.8])[k]
    if control.kind == 'int':
        return {'render.width': 48, 'render.height': 40}.get(control.id, (3, 5)[k])
    lo, hi = control.lo, control.hi
    f = (0.37, 0.61)[k]
    if control.kind == 'log':
        lo = max(lo, 1e-3)
        return float(lo * (hi / lo) ** f)
    return float(lo + f * (hi - lo))


def frozen_frames_check(scene, folder):
    """The body of test_frozen_frames_follow_every_control, run in a fresh process."""
    from fakefur_mi.viewer import View
    if scene == 'fig4':
        path = XML
    else:
        from test_layer import XML as LAYER_XML
        path = os.path.join(folder, 'ball.xml')
        with open(path, 'w') as f:
            f.write(LAYER_XML)
    v = View(path, res=RES, spp=4)

    def frame_is_the_scenes(what):
        v.render_frame()
        want = np.array(mi.render(v.scene, spp=1, seed=1))
        assert np.abs(v.image() - want).max() < 1e-5, what
        assert v._frozen.frozen is not None, what  # recorded, not fallen back

    frame_is_the_scenes('first frame')
    kinds = set()
    for cid, control in list(v.controls.items()):
        if cid.endswith('surface_cos_max'):
            continue  # moved with surface_cos_min (it must stay above it)
        if scene == 'layer' and cid.endswith('tangent_space'):
            continue  # a world-space tangent over a sphere: no one layer height (refused)
        frozen = v._frozen
        v.set({cid: changed_value(control)})
        frame_is_the_scenes(cid)
        assert (v._frozen is not frozen) == (control.reload or cid in ('render.width',
                                                                       'render.height')), cid
        kinds.add(control.kind)
    assert {'color', 'linear', 'log', 'int', 'bool'} | ({'choice'} if scene == 'fig4' else
                                                          {'vector'}) <= kinds, kinds
    v.move(orbit=(25, -8), zoom=0.8)
    frame_is_the_scenes('camera')
    frozen, recordings = v._frozen, v._frozen.frozen.n_recordings
    for cid, control in list(v.controls.items()):
        if control.reload or cid.startswith('render.') or cid.endswith('surface_cos_max'):
            continue
        v.set({cid: changed_value(control, 1)})
        frame_is_the_scenes(cid + ', again')
    v.move(orbit=(-10, 4), pan=(3, 1))
    frame_is_the_scenes('camera, again')
    assert v._frozen is frozen and frozen.frozen.n_recordings == recordings


@pytest.mark.parametrize('scene', ['fig4', 'layer'])
def test_frozen_frames_follow_every_control(variant_llvm_ad_rgb, scene, tmp_path):
    """The view's frames replay a frozen recording of the render (dr.freeze), so that
    the plugins' Python code is not traced again for each frame. After a change of any
    control (each parameter, the lights, the kernel switches, the film's size) and a
    camera move, the frame equals mi.render of the view's scene with the same seed,
    which is traced anew: a replay that missed a change would show the old value.
    A reload or a new film size starts a new frozen render; once each parameter has
    been changed, changing them all again, and moving the camera, records nothing
    anew (each frame a replay). Figure 4, and a sphere with the fur layer, whose
    length and tangent reload the scene to grow the shell anew. In a fresh process,
    as `fakefur view` runs: Dr.Jit freezes no render that reaches a plugin outside
    the scene, and other tests keep some alive (next test)."""
    import subprocess
    import sys
    code = ('import sys; sys.path.insert(0, sys.argv[1]); import mitsuba as mi; '
            'mi.set_variant("llvm_ad_rgb"); import test_view; '
            'test_view.frozen_frames_check(sys.argv[2], sys.argv[3])')
    run = subprocess.run([sys.executable, '-c', code, os.path.join(ROOT, 'tests'), scene,
                          str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]


def test_frames_are_traced_where_a_plugin_outside_the_scene_is_alive(variant_llvm_ad_rgb,
                                                                     capfd):
    """A BSDF loaded on its own (not in the view's scene) stops Dr.Jit from freezing
    the render: the view says so once and renders each frame traced, as mi.render."""
    from fakefur_mi.viewer import View
    stray = mi.load_dict({'type': 'fakefur'})  # alive through the test
    v = View(XML, res=RES, spp=4)
    capfd.readouterr()
    for k in range(3):
        v.render_frame()
    assert v._frozen.frozen is None
    log = capfd.readouterr()
    assert (log.out + log.err).count('frames are traced, not frozen') == 1
    want = sum(np.array(mi.render(v.scene, spp=1, seed=k + 1)) for k in range(3)) / 3
    assert np.abs(v.image() - want).max() < 1e-5
    del stray


def test_frames_accumulate(view):
    """Progressive: the mean of 1-spp frames; its noise falls as 1/sqrt(spp)."""
    for _ in range(4):
        view.render_frame()
    a = view.image()
    assert view.spp == 4
    ref = np.array(mi.render(view.scene, spp=64, seed=99))
    one = np.array(mi.render(view.scene, spp=1, seed=98))
    e4, e1 = np.mean((a - ref) ** 2), np.mean((one - ref) ** 2)
    assert e4 < 0.5 * e1   # 1/4 of the variance, with the reference's own noise


def test_kernel_switches_reload_and_keep_what_was_set(view):
    view.set({'dog.bsdf.density': 4.0})
    view.move(orbit=(30, 0))
    camera = view.camera_to_world.copy()
    view.render_frame()
    ms = view.image()
    view.set({'dog.bsdf.multiple_scattering': False})
    s = specs(view)
    assert s['dog.bsdf.multiple_scattering']['value'] is False
    assert s['dog.bsdf.density']['value'] == 4.0
    assert np.array_equal(view.camera_to_world, camera)
    view.render_frame()
    ss = view.image()
    assert ss.mean() < ms.mean()  # single scattering loses light (the furnace)


def render_saved(path, spp, tmp_path):
    from fakefur_mi.cli import main
    out = tmp_path / 'again.exr'
    assert main(['render', str(path), '-o', str(out), '--spp', str(spp),
                 '--variant', 'llvm_ad_rgb']) == 0
    return read_exr(str(out))[0]


@pytest.mark.parametrize('scene', [XML, PY], ids=['xml', 'py'])
def test_the_saved_look_renders_exactly_as_the_view(variant_llvm_ad_rgb, scene, tmp_path):
    """Change parameters, lights, camera, resolution; save; `fakefur render` of the
    saved XML gives the image the view's scene gives (same spp and seed)."""
    from fakefur_mi.scene import render_passes
    from fakefur_mi.viewer import View
    view = View(scene, res=RES, spp=4)
    view.set({'dog.bsdf.density': 7.5, 'dog.bsdf.hair_color': '#40a0c0',
              'dog.bsdf.exponent': 55.0, 'dog.bsdf.hair_count': 12,
              'key.azimuth': 60.0, 'key.elevation': 20.0, 'key.strength': 2.5,
              'ambient.strength': 0.1, 'render.width': 72, 'render.height': 40,
              'render.spp': 3})
    view.move(orbit=(-40, 12), pan=(3, -2), zoom=0.7)
    view.render_frame()
    old_mask = os.umask(0o027)
    try:
        exr, png, xml = view.save(tmp_path / 'looks')
    finally:
        os.umask(old_mask)
    assert [os.path.basename(p) for p in (exr, png, xml)] == [
        f'dachshund_fig4-001{e}' for e in ('.exr', '.png', '.xml')]
    assert sorted(os.listdir(tmp_path / 'looks')) == sorted(os.path.basename(p)
                                                             for p in (exr, png, xml))
    for p in (exr, png, xml):
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o640
    img, header = read_exr(exr)
    assert img.shape == (40, 72, 3) and header['fakefur_spp'] == '1'
    expect = render_passes(view.scene, 3, 0, progress=False)
    again = render_saved(xml, 3, tmp_path)
    assert again.shape == expect.shape
    assert np.max(np.abs(again - expect)) <= 1e-5 * max(1.0, float(expect.max()))
    if scene == XML:  # the scene keeps its <default>: -D density still works on it
        root = ET.parse(xml).getroot()
        assert next(d for d in root.iter('default')).get('value') == '7.5'
    # a second save does not overwrite the first
    assert os.path.basename(view.save(tmp_path / 'looks')[0]) == 'dachshund_fig4-002.exr'


def test_a_python_scene_becomes_the_same_xml_scene(variant_llvm_ad_rgb):
    """The dict scene as a tree loads to the scene mi.load_dict makes (same image)."""
    from fakefur_mi import xmlscene
    from fakefur_mi.scene import run_scene_script, set_resolution
    d = run_scene_script(PY, {'density': 5})
    a = mi.load_dict(d)
    b = mi.load_string(xmlscene.to_text(xmlscene.dict_to_tree(d)))
    for s in (a, b):
        set_resolution(s, RES)
    ia, ib = (np.array(mi.render(s, spp=2, seed=1)) for s in (a, b))
    assert np.max(np.abs(ia - ib)) <= 1e-5


def test_number_reads_back_as_the_same_float():
    from fakefur_mi.xmlscene import number
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.standard_normal(500) * 10.0 ** rng.integers(-30, 30, 500),
                         [0.0, 1.0, -2.5e-5, 3e9, 0.1]]).astype(np.float32)
    for x in xs:
        assert np.float32(float(number(x))) == x


@pytest.mark.parametrize('args, words', [
    (['--port', '70000'], ['--port', '[0, 65535]', '70000']),
    (['--port', 'http'], ['--port', 'whole number']),
    (['--res', '320'], ['--res', 'WIDTHxHEIGHT']),
    (['-o', XML], ['-o', 'is not a folder']),
    (['--variant', 'scalar_rgb'], ['llvm_*_rgb or cuda_*_rgb', 'scalar_rgb']),
    (['--host', '203.0.113.7'], ['cannot serve on 203.0.113.7']),
])
def test_view_command_refuses_bad_input_in_one_line(args, words, capsys, tmp_path):
    from fakefur_mi.cli import main
    out = [] if '-o' in args else ['-o', str(tmp_path / 'saved')]
    assert main(['view', '--no-browser', *args, *out]) != 0
    err = [line for line in capsys.readouterr().err.splitlines()
           if line.strip() and not line.startswith('fakefur: using variant')]
    assert len(err) == 1 and err[0].startswith('fakefur: error: '), err
    for w in words:
        assert w in err[0], err[0]
    assert not (tmp_path / 'saved').exists()


def test_the_layers_height_controls_grow_it_anew(variant_llvm_ad_rgb, tmp_path):
    """Under a coat with the fur layer, the length reloads the scene, so that the
    shell stands at the new height; the density (which the layer reads) does not.
    Without the layer, the length does not reload either."""
    from fakefur_mi.viewer import View
    from test_layer import T_Z, XML as LAYER_XML
    path = tmp_path / 'ball.xml'
    path.write_text(LAYER_XML)
    v = View(str(path), res=(16, 16), spp=1)
    assert v.controls['ball.bsdf.length'].reload
    assert not v.controls['ball.bsdf.density'].reload

    def top():
        shell = next(s for s in v.scene.shapes() if s.id() == 'ball_shell')
        return np.array(shell.bbox().max)

    assert np.allclose(top(), 1.0 + 0.08 * T_Z, rtol=1e-5)
    v.set({'ball.bsdf.length': 0.16})
    assert np.allclose(top(), 1.0 + 0.16 * T_Z, rtol=1e-5)
    assert v.controls['ball.bsdf.length'].value == pytest.approx(0.16)
    v.render_frame()
    assert np.all(np.isfinite(v.image()))
    path.write_text(LAYER_XML.replace('<boolean name="shell" value="true"/>', ''))
    assert not View(str(path), res=(16, 16), spp=1).controls['ball.bsdf.length'].reload


def test_a_coat_with_the_fur_layer_views_with_it(variant_llvm_ad_rgb, tmp_path):
    """A scene whose coat has "shell" gets its layer in the view, and the coat's
    density control drives it (the layer reads the coat's textures): more hair at
    the outline darkens the bright sky behind it."""
    from fakefur_mi.viewer import View
    from test_layer import XML as LAYER_XML
    path = tmp_path / 'ball.xml'
    path.write_text(LAYER_XML)
    v = View(str(path), res=(32, 32), spp=2)
    assert sorted(s.id() for s in v.scene.shapes()) == ['ball', 'ball_shell']
    ys, xs = np.mgrid[0:32, 0:32]
    rad = np.hypot(xs + 0.5 - 16, ys + 0.5 - 16) / 16
    ring = (rad > 0.86) & (rad < 0.91)
    means = []
    for density in (41700.0, 4170.0):
        v.set({'ball.bsdf.density': density})
        for _ in range(16):
            v.render_frame()
        means.append(v.image()[ring].mean())
    assert means[1] > means[0] + 0.02


SAVE_XML = '''<?xml version="1.0" encoding="utf-8"?>
<!-- a scene of its own -->
<scene version="3.0.0">
    <default name="shell" value="false"/>
    <!-- a comment at the top -->
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, -4, 0" target="0, 0, 0" up="0, 0, 1"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film>
    </sensor>
    <shape type="sphere" id="ball">
        <bsdf type="fakefur">
            <!-- a comment inside the coat -->
            <float name="density" value="$density"/>
            <float name="length" value="0.08"/>
            <float name="radius_base" value="1e-4"/>
            <float name="radius_tip" value="5e-5"/>
            <boolean name="shell" value="$shell"/>
        </bsdf>
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="1, 1, -1"/>
        <rgb name="irradiance" value="2, 2, 2"/>
    </emitter>
</scene>
'''


@pytest.mark.parametrize('shell', ['false', 'true'])
def test_save_writes_what_is_on_screen(variant_llvm_ad_rgb, tmp_path, shell):
    """Save keeps every comment (at the top and inside an object), writes the -D values
    the view was started with as the scene's <default>s (a new one where the scene had
    none), and keeps the lights with their ids and controls, with the fur layer too
    (there the lights had lost their ids, and a changed light failed the Save): the
    saved scene, loaded with no -D, has the view's values."""
    from fakefur_mi.viewer import View
    path = tmp_path / 'mine.xml'
    path.write_text(SAVE_XML)
    v = View(str(path), {'shell': shell, 'density': '30000'}, res=(16, 16), spp=4)
    assert {'sun.strength', 'sun.azimuth', 'sun.elevation'} <= set(v.controls)
    v.set({'sun.strength': 3.0, 'ball.bsdf.ks': 0.25})
    v.render_frame()
    saved = v.save(str(tmp_path / 'out'))[2]
    text = open(saved).read()
    for comment in ('<!-- a scene of its own -->', '<!-- a comment at the top -->',
                    '<!-- a comment inside the coat -->'):
        assert comment in text, text
    root = ET.parse(saved).getroot()
    defaults = {e.get('name'): e.get('value') for e in root if e.tag == 'default'}
    assert defaults == {'shell': shell, 'density': '30000'}
    sun = next(e for e in root if e.get('id') == 'sun')
    assert sun.find("rgb[@name='irradiance']").get('value') == '3, 3, 3'
    again = View(saved, res=(16, 16), spp=4)
    assert sorted(s.id() for s in again.scene.shapes()) == (
        ['ball', 'ball_shell'] if shell == 'true' else ['ball'])
    for cid in ('sun.strength', 'ball.bsdf.ks', 'ball.bsdf.density'):
        assert again.controls[cid].value == pytest.approx(v.controls[cid].value), cid
