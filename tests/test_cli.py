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
    """The one line a failed command printed (progress bars aside)."""
    lines = [l for l in r.stderr.splitlines() if l.strip()]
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
    # Table 1's sparse coat (-D density=1) shows the (brighter) skin: the dog brightens
    assert b.mean() > 1.1 * a.mean()
    assert np.allclose(a, c, atol=1e-6) or abs(a.mean() - c.mean()) < 0.01 * a.mean()
    assert dog.any()


BAD = [
    (['render', 'no/such/scene.xml'], 'argument scene: "no/such/scene.xml" does not exist'),
    (['render', '{malformed}', '--variant', 'scalar_rgb'], 'cannot load'),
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


@pytest.mark.parametrize('args,message', BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_input_is_one_line(tmp_path, args, message):
    args = [a if a != '{malformed}' else str(tmp_path / 'bad.xml') for a in args]
    (tmp_path / 'bad.xml').write_text('<scene version="3.0.0"><shape type="sphere">')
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
