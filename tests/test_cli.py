"""The fakefur command line: render, turntable, figures, and its errors."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, 'scenes', 'dachshund_fig4.xml')


def fakefur(*args, cwd=None, timeout=300):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def error_line(r):
    """The one line a failed command printed (the variant line and progress bars aside)."""
    lines = [l for l in r.stderr.splitlines() if l.strip() and ' ETA ' not in l]
    assert r.returncode != 0
    assert 'Traceback' not in r.stderr, r.stderr
    assert len(lines) <= 2 and lines[-1].startswith('fakefur: error: '), r.stderr
    return lines[-1]


def test_render_writes_exr_and_png(tmp_path):
    from fakefur_mi.images import read_exr
    from PIL import Image
    out = tmp_path / 'sub' / 'fig4.exr'
    r = fakefur('render', SCENE, '-o', str(out), '--spp', '4', '--res', '48x24',
                '--seed', '3', '--variant', 'llvm_ad_rgb')
    assert r.returncode == 0, r.stderr
    assert 'using variant llvm_ad_rgb' in r.stderr
    assert '4/4' in r.stderr and 'ETA' in r.stderr  # the progress bar over passes
    img, header = read_exr(str(out))
    assert img.shape == (24, 48, 3) and np.all(np.isfinite(img)) and img.mean() > 0.05
    assert header['fakefur_spp'] == 4 and header['fakefur_seed'] == 3
    assert header['fakefur_variant'] == 'llvm_ad_rgb'
    assert header['fakefur_scene'] == SCENE and header['fakefur_render_time_s'] > 0
    png = np.array(Image.open(tmp_path / 'sub' / 'fig4.png'))
    assert png.shape == (24, 48, 3)
    # the PNG is the EXR, sRGB-encoded
    expected = np.clip(img, 0, 1)
    expected = np.where(expected <= 0.0031308, 12.92 * expected,
                        1.055 * expected ** (1 / 2.4) - 0.055) * 255
    assert np.max(np.abs(png - expected)) <= 1.0
    assert not [f for f in os.listdir(tmp_path / 'sub') if f.startswith('.fakefur-')]


@pytest.mark.parametrize('variant', ['llvm_ad_mono', 'llvm_ad_spectral'])
def test_render_writes_its_png_in_mono_and_spectral_variants(variant, tmp_path):
    """A mono variant's image is luminance (one channel): the EXR and the PNG are grey,
    the PNG the sRGB of the EXR; the close-up (its coat with the fur layer) in both."""
    from fakefur_mi.images import read_exr
    from PIL import Image
    import mitsuba as mi
    if variant not in mi.variants():
        pytest.skip(f'{variant} is not built into this Mitsuba')
    out = tmp_path / 'closeup.exr'
    r = fakefur('render', os.path.join(ROOT, 'scenes', 'dachshund_closeup.xml'), '-o',
                str(out), '--spp', '2', '--res', '24x16', '--variant', variant)
    assert r.returncode == 0, r.stderr
    img, _ = read_exr(str(out))
    png = np.array(Image.open(tmp_path / 'closeup.png'))
    assert img.shape == (16, 24, 3) and png.shape == (16, 24, 3)
    assert np.all(np.isfinite(img)) and img.mean() > 0.01
    if variant.endswith('_mono'):
        assert np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 0],
                                                                          img[..., 2])
    expected = np.clip(img, 0, 1)
    expected = np.where(expected <= 0.0031308, 12.92 * expected,
                        1.055 * expected ** (1 / 2.4) - 0.055) * 255
    assert np.max(np.abs(png - expected)) <= 1.0


def test_render_defaults(tmp_path):
    """A bare `fakefur render` renders Figure 4 with the fastest variant."""
    r = fakefur('render', '--spp', '1', '--res', '16x8', cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / 'renders' / 'dachshund_fig4.exr').exists()
    assert (tmp_path / 'renders' / 'dachshund_fig4.png').exists()
    assert 'using variant llvm_ad_rgb' in r.stderr or 'cuda' in r.stderr


def test_define_and_python_scene(tmp_path):
    from fakefur_mi.images import read_exr
    args = ['--spp', '8', '--res', '48x24', '--variant', 'llvm_ad_rgb']
    assert fakefur('render', SCENE, '-o', str(tmp_path / 'a.exr'), *args).returncode == 0
    r = fakefur('render', SCENE, '-o', str(tmp_path / 'b.exr'), '-D', 'density=1', *args)
    assert r.returncode == 0, r.stderr
    py = os.path.join(ROOT, 'scenes', 'dachshund_fig4.py')
    r = fakefur('render', py, '-o', str(tmp_path / 'c.exr'), *args)
    assert r.returncode == 0, r.stderr
    a, _ = read_exr(str(tmp_path / 'a.exr'))
    b, hb = read_exr(str(tmp_path / 'b.exr'))
    c, _ = read_exr(str(tmp_path / 'c.exr'))
    assert hb['fakefur_defines'] == 'density=1'
    dog = a.mean(axis=2) > 0
    # -D density=1 reached the coat: Table 1's sparse coat shows the skin, and the dog
    # (the pixels where the two differ) changes colour; the background does not
    m = np.abs(a - b).max(axis=2) > 0.01
    assert 50 < m.sum() < 0.6 * m.size
    assert np.abs(a[m] - b[m]).mean() > 0.03
    assert np.allclose(a, c, atol=1e-6) or abs(a.mean() - c.mean()) < 0.01 * a.mean()
    assert dog.any()


BAD = [
    (['render', 'no/such/scene.xml'], 'argument scene: "no/such/scene.xml" does not exist'),
    (['render', '{malformed}', '--variant', 'scalar_rgb'], 'cannot load'),
    # Mitsuba's multi-line error keeps its first line: what and where, then the list
    (['render', '{path}', '-D', 'integrator=direct', '--variant', 'scalar_rgb'],
     'path.xml (line 3, col 6): Found 1 unreferenced property in integrator plugin of type "direct": '
     'integer "max_depth": 6'),
    (['render', SCENE, '--variant', 'llvm_ad_rbg'], 'unknown variant "llvm_ad_rbg"'),
    (['render', SCENE, '-D', 'density'], 'argument -D: bad value "density": expected name=value'),
    (['render', SCENE, '-D', 'densty=3'], 'the scene declares no parameter "densty"'),
    (['render', SCENE, '-D', 'density=-3'], '"density" must be >= 0, got a value of -3'),
    (['render', SCENE, '--res', '64by32'], 'argument --res: bad value "64by32"'),
    (['render', SCENE, '--spp', '0'], 'argument --spp: must be >= 1, got 0'),
    (['render', SCENE, '--spp', 'many'], 'argument --spp: expected a whole number, got "many"'),
    (['render', SCENE, '-o', 'out.png'], 'argument -o/--output: "out.png" must end in .exr'),
    (['render', SCENE, '--bogus'], 'unrecognized arguments: --bogus'),
    (['paint'], "argument COMMAND: invalid choice: 'paint'"),
    (['comb', SCENE, '-o', 'x.ply', '--comb', '1,2'], 'argument --comb: bad value "1,2"'),
    (['comb', SCENE, '-o', 'x.ply'], 'must be an .obj, .ply or .serialized file'),
    (['render', SCENE, '-o', '/proc/fakefur/out.exr'], 'cannot write "/proc/fakefur/out.exr"'),
    (['turntable', SCENE, '--frames', '1'], 'argument --frames: must be >= 2, got 1'),
    (['turntable', SCENE, '--fps', 'nan'], 'argument --fps: must be a number > 0, got nan'),
]


PATH_SCENE = '''<scene version="3.0.0">
    <default name="integrator" value="path"/>
    <integrator type="$integrator"><integer name="max_depth" value="6"/></integrator>
    <shape type="sphere"><bsdf type="diffuse"/></shape>
</scene>
'''


@pytest.mark.parametrize('args,message', BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_input_is_one_line(tmp_path, args, message):
    files = {'{malformed}': 'bad.xml', '{path}': 'path.xml'}
    args = [str(tmp_path / files[a]) if a in files else a for a in args]
    (tmp_path / 'bad.xml').write_text('<scene version="3.0.0"><shape type="sphere">')
    (tmp_path / 'path.xml').write_text(PATH_SCENE)
    r = fakefur(*args, cwd=tmp_path)
    assert message in error_line(r), r.stderr
    assert not os.path.exists(tmp_path / 'renders')


def test_ctrl_c_leaves_nothing(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    out = tmp_path / 'big.exr'
    p = subprocess.Popen([sys.executable, '-m', 'fakefur_mi.cli', 'render', SCENE, '-o',
                          str(out), '--spp', '4096', '--res', '320x160', '--variant',
                          'llvm_ad_rgb'], env=env, stderr=subprocess.PIPE, text=True)
    seen = ''
    t0 = time.time()
    while '1/16' not in seen and time.time() - t0 < 120:  # a pass has finished
        seen += p.stderr.read(1)
    p.send_signal(signal.SIGINT)
    rest = p.communicate(timeout=120)[1]
    assert p.returncode == 130, seen + rest
    assert 'interrupted; no output written' in rest and 'Traceback' not in rest
    assert os.listdir(tmp_path) == []


def test_turntable(tmp_path):
    from PIL import Image
    out = tmp_path / 'spin.gif'
    r = fakefur('turntable', SCENE, '--frames', '4', '--res', '32x16', '--spp', '2', '-o',
                str(out), '--variant', 'llvm_ad_rgb')
    assert r.returncode == 0, r.stderr
    gif = Image.open(out)
    assert gif.n_frames == 4 and gif.size == (32, 16)
    frames = []
    for k in range(4):
        gif.seek(k)
        frames.append(np.array(gif.convert('RGB'), dtype=np.float64))
    assert np.abs(frames[0] - frames[1]).mean() > 2  # the camera moved
    sheet = Image.open(tmp_path / 'spin_sheet.png')
    assert sheet.size == (4 * 32 + 3 * 4, 16)


def test_figures(tmp_path):
    from PIL import Image
    out = tmp_path / 'fig.png'
    r = fakefur('figures', '--res', '64x32', '--spp', '2', '-o', str(out), '--variant',
                'llvm_ad_rgb')
    assert r.returncode == 0, r.stderr
    img = np.array(Image.open(out))
    assert img.shape[1] == 3 * 64 + 2 * 6 and img.shape[0] > 2 * 32  # 3 x 2 panels, captions


# -- the careless user ---------------------------------------------------------------

def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


DOG_XML = """<scene version="3.0.0">
  <integrator type="path"/>
  <shape type="ply" id="dog">
    <string name="filename" value="{mesh}"/>
    <bsdf type="fakefur">{fur}</bsdf>
  </shape>
  <sensor type="perspective"><transform name="to_world">
    <lookat origin="1, 1, -45" target="0, 0, 0" up="0, 1, 0"/></transform></sensor>
  <emitter type="constant"/>
</scene>"""
MESH = os.path.join(ROOT, 'scenes', 'meshes', 'dachshund.ply')
ATTR = ('<texture type="mesh_attribute" name="tangent"><string name="name" value="{}"/>'
        '</texture>')

CARELESS = [
    ('typo', '<float name="densty" value="10"/>',
     'unreferenced property "densty" (did you mean "density"?)'),
    ('misspelt attribute', ATTR.format('vertex_hiar') +
     '<string name="tangent_space" value="world"/>',
     'the tangent reads the mesh attribute "vertex_hiar", which shape "dog" does not '
     'have; it has "vertex_hair"'),
    ('checkerboard tangent', '<texture type="checkerboard" name="tangent"/>',
     '"tangent" needs three components per point, and a Checkerboard texture gives one'),
]


@pytest.mark.parametrize('fur,message', [c[1:] for c in CARELESS],
                         ids=[c[0] for c in CARELESS])
def test_scene_mistakes_are_one_line(tmp_path, fur, message):
    scene = write(tmp_path, 's.xml', DOG_XML.format(mesh=MESH, fur=fur))
    r = fakefur('render', scene, '--res', '16x8', '--spp', '1', cwd=tmp_path)
    assert message in error_line(r), r.stderr
    assert '(see above)' not in r.stderr and os.listdir(tmp_path) == ['s.xml']


def test_mesh_attribute_in_local_space_warns(tmp_path):
    scene = write(tmp_path, 's.xml', DOG_XML.format(mesh=MESH, fur=ATTR.format('vertex_hair')))
    r = fakefur('render', scene, '--res', '16x8', '--spp', '1', '-o', str(tmp_path / 'o.exr'))
    assert r.returncode == 0, r.stderr
    assert 'WARN' in r.stderr and 'in the local shading frame' in r.stderr
    assert 'value="world"' in r.stderr


BOOM = '''
import mitsuba as mi

class Boom(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
        self.m_components = [self.m_flags]

    def sample(self, ctx, si, s1, s2, active=True):
        raise ValueError('the boom BSDF cannot sample')

    def eval(self, ctx, si, wo, active=True):
        raise ValueError('the boom BSDF cannot eval')

    def pdf(self, ctx, si, wo, active=True):
        return 0.0


def make_scene(**params):
    mi.register_bsdf('boom', lambda props: Boom(props))
    return {'type': 'scene', 'integrator': {'type': 'path'},
            'ball': {'type': 'sphere', 'bsdf': {'type': 'boom'}},
            'sensor': {'type': 'perspective',
                       'film': {'type': 'hdrfilm', 'width': 8, 'height': 8}},
            'light': {'type': 'constant'}}
'''


def test_error_inside_a_kernel_is_one_line(tmp_path):
    """An exception raised while a kernel is traced shows its own message, not Dr.Jit's
    '(see above)' wrapper."""
    scene = write(tmp_path, 'boom.py', BOOM)
    r = fakefur('render', scene, '-o', str(tmp_path / 'out' / 'b.exr'), '--variant',
                'llvm_ad_rgb')
    assert r.returncode == 1
    assert error_line(r) == 'fakefur: error: the boom BSDF cannot eval'
    assert sorted(os.listdir(tmp_path)) == ['boom.py']  # nor the folder it would have made


def test_huge_film_is_refused_before_rendering(tmp_path):
    r = fakefur('render', SCENE, '--res', '30000x30000', cwd=tmp_path)
    line = error_line(r)
    assert 'a 30000x30000 film needs about' in line and 'GiB is free' in line
    assert '(--res)' in line and os.listdir(tmp_path) == []


def test_unwritable_output_is_found_before_any_work(tmp_path):
    r = fakefur('render', SCENE, '-o', '/proc/fakefur/out.exr')
    assert 'cannot write "/proc/fakefur/out.exr"' in error_line(r)
    assert 'using variant' not in r.stderr  # refused by the parser, before loading
    ro = tmp_path / 'ro'
    ro.mkdir()
    os.chmod(ro, 0o555)
    if os.access(ro, os.W_OK) and os.getuid() == 0:
        return  # root writes anywhere; /proc above is the case that still fails
    r = fakefur('render', SCENE, '-o', str(ro / 'x.exr'))
    assert 'cannot write' in error_line(r)


@pytest.mark.parametrize('umask,mode', [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_get_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        r = fakefur('render', SCENE, '--res', '16x8', '--spp', '1', '-o',
                    str(tmp_path / 'a.exr'))
    finally:
        os.umask(old)
    assert r.returncode == 0, r.stderr
    for f in ('a.exr', 'a.png'):
        assert (os.stat(tmp_path / f).st_mode & 0o777) == mode, f


def test_stale_temporaries_are_swept(tmp_path):
    """A temporary left by a process that died (a segfault: no handler runs) goes at the
    next write into that folder; one of a live process stays."""
    dead = tmp_path / '.fakefur-999999999-abc.exr'
    live = tmp_path / f'.fakefur-{os.getpid()}-abc.exr'
    dead.write_bytes(b'partial')
    live.write_bytes(b'partial')
    r = fakefur('render', SCENE, '--res', '16x8', '--spp', '1', '-o', str(tmp_path / 'a.exr'))
    assert r.returncode == 0, r.stderr
    assert not dead.exists() and live.exists()


def test_sigterm_leaves_nothing(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen([sys.executable, '-m', 'fakefur_mi.cli', 'render', SCENE, '-o',
                          str(tmp_path / 'big.exr'), '--spp', '4096', '--res', '320x160',
                          '--variant', 'llvm_ad_rgb'], env=env, stderr=subprocess.PIPE,
                         text=True)
    seen = ''
    t0 = time.time()
    while '1/16' not in seen and time.time() - t0 < 120:
        seen += p.stderr.read(1)
    p.send_signal(signal.SIGTERM)
    rest = p.communicate(timeout=120)[1]
    assert p.returncode == 128 + signal.SIGTERM, seen + rest
    assert 'SIGTERM; no output written' in rest and 'Traceback' not in rest
    assert os.listdir(tmp_path) == []


TYPED = '''
def make_scene(combed=True, count=1, scale=1.0, tint=(1.0, 1.0, 1.0), name='x'):
    assert combed is False, repr(combed)
    assert count == 3 and isinstance(count, int), repr(count)
    assert scale == 2.5 and isinstance(scale, float), repr(scale)
    assert tint == [0.5, 0.25, 1.0], repr(tint)
    assert name == 'fur', repr(name)
    return {'type': 'scene', 'integrator': {'type': 'path'}, 'sensor': {'type': 'perspective',
            'film': {'type': 'hdrfilm', 'width': 4, 'height': 4}},
            'ball': {'type': 'sphere', 'bsdf': {'type': 'fakefur'}},
            'light': {'type': 'constant'}}
'''


def test_defines_are_typed_for_python_scenes(tmp_path):
    scene = write(tmp_path, 'typed.py', TYPED)
    r = fakefur('render', scene, '-D', 'combed=False', '-D', 'count=3', '-D', 'scale=2.5',
                '-D', 'tint=0.5, 0.25, 1', '-D', 'name=fur', '--spp', '1', '-o',
                str(tmp_path / 't.exr'))
    assert r.returncode == 0, r.stderr
