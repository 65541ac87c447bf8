"""A package, not a checkout: a wheel installed into a fresh virtual environment.

Builds the wheel, installs it (the base install, no extras) into a new venv beside
another numpy than constraints.txt's (NUMPY_BESIDE, which pyproject.toml's range
allows: a library must not pin its users) and runs the installed ``fakefur`` from a
folder outside the checkout: the default scene renders (its scene and mesh come from
the package), ``fakefur fit`` names the extra it needs before doing any work, and the
``mitsuba`` entry point is declared. The build itself warns of nothing. Slow (a venv
and an install from pip's cache): about a minute.
"""

import os
import subprocess
import sys
import venv

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NUMPY_BESIDE = '2.3.5'  # the lower end of the range, a minor version below the pinned


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, **kw)
    assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
    return r


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp('pkg')
    dist = base / 'dist'
    build = run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '-v', '-w', str(dist),
                 ROOT])
    wheels = list(dist.glob('fakefur_mi-*.whl'))
    assert len(wheels) == 1
    env_dir = base / 'venv'
    venv.create(env_dir, with_pip=True)
    py = env_dir / 'bin' / 'python'
    run([str(py), '-m', 'pip', 'install', '-q', str(wheels[0]), f'numpy=={NUMPY_BESIDE}'])
    return base, env_dir, build.stdout + build.stderr


def test_the_build_warns_of_nothing(installed):
    """No setuptools warning (a data folder not in ``packages``, a deprecated licence
    table) in the wheel's build log."""
    log = installed[2]
    warnings = [line.strip() for line in log.splitlines()
                if ('Warning' in line or 'warning:' in line.lower() or '!!' in line)
                and 'byte-compiling is disabled' not in line]  # pip's own, for wheels
    assert warnings == [], warnings[:10]


def test_the_wheel_installs_beside_another_numpy(installed):
    _, env_dir, _ = installed
    r = run([str(env_dir / 'bin' / 'python'), '-c', 'import numpy; print(numpy.__version__)'])
    pinned = [line.split('==')[1] for line in open(os.path.join(ROOT, 'constraints.txt'))
              if line.startswith('numpy==')]
    assert r.stdout.strip() == NUMPY_BESIDE and pinned and pinned[0] != NUMPY_BESIDE


def test_wheel_ships_the_scenes(installed):
    import zipfile
    base = installed[0]
    names = zipfile.ZipFile(next((base / 'dist').glob('*.whl'))).namelist()
    for f in ('fakefur_mi/scenes/dachshund_fig4.xml', 'fakefur_mi/scenes/dachshund.py',
              'fakefur_mi/scenes/meshes/dachshund.ply', 'fakefur_mi/scenes/make_dachshund.py',
              'fakefur_mi/static/view.html'):
        assert f in names, f
    assert not [n for n in names if n.startswith('scenes/') or n.startswith('tests/')]


def test_installed_render_from_anywhere(installed, tmp_path):
    base, env_dir = installed[:2]
    clean = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV')}
    r = run([str(env_dir / 'bin' / 'fakefur'), 'render', '--res', '48x24', '--spp', '4'],
            cwd=tmp_path, env=clean)
    assert 'renders/dachshund_fig4.exr' in r.stderr
    from fakefur_mi.images import read_exr
    img, header = read_exr(str(tmp_path / 'renders' / 'dachshund_fig4.exr'))
    assert img.shape == (24, 48, 3) and np.all(np.isfinite(img)) and img.mean() > 0.02
    assert str(env_dir) in header['fakefur_scene']  # the installed copy, not the checkout
    # the fit names its extra before doing any work
    out = tmp_path / 'fit'
    r = subprocess.run([str(env_dir / 'bin' / 'fakefur'), 'fit', header['fakefur_scene'],
                        str(tmp_path / 'renders' / 'dachshund_fig4.png'), '--params',
                        'density', '-o', str(out / 'f.xml')], cwd=tmp_path, env=clean,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        'fakefur: error: fakefur fit draws its plot with matplotlib, which is not '
        'installed: pip install "fakefur_mi[fit]"')
    assert 'fit' not in os.listdir(tmp_path)
    # and so does the viewer
    r = subprocess.run([str(env_dir / 'bin' / 'fakefur'), 'view', '--no-browser'],
                       cwd=tmp_path, env=clean, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        'fakefur: error: fakefur view serves its page with aiohttp, which is not installed: '
        'pip install "fakefur_mi[view]"')
    # the entry point that Mitsuba 3.10 uses, and what it does
    # (PR #1943): its value is a module, imported when a variant becomes active and
    # reloaded on each change of variant; each import registers for the variant
    code = ('import importlib, importlib.metadata as m, mitsuba as mi; '
            'ep = [e for e in m.entry_points(group="mitsuba") if e.name == "fakefur"]; '
            'assert len(ep) == 1, ep; mi.set_variant("scalar_rgb"); '
            'mod = importlib.import_module(ep[0].value); '
            'print(mi.load_dict({"type": "fakefur"})); '
            'mi.set_variant("scalar_spectral"); importlib.reload(mod); '
            'print(mi.variant(), type(mi.load_dict({"type": "fakefur_shell", '
            '"coat": {"type": "fakefur", "length": 0.1, "radius_base": 1e-3, '
            '"radius_tip": 1e-3}, "skin": {"type": "sphere"}, '
            '"layer": {"type": "sphere"}})).__name__)')
    r = run([str(env_dir / 'bin' / 'python'), '-c', code], cwd=tmp_path, env=clean)
    assert r.stdout.startswith('FakeFur[')
    assert r.stdout.strip().splitlines()[-1] == 'scalar_spectral FakeFurShell'


def test_the_entry_points_module_registers_on_import_and_reload():
    """Mitsuba 3.10's discovery (PR #1943) imports the entry point's module when a
    variant becomes active and reloads it on each change: each import registers the
    plugins for the active variant. In a fresh process, as Mitsuba would do it, with
    the module named by the package's own metadata."""
    import tomllib
    with open(os.path.join(ROOT, 'pyproject.toml'), 'rb') as fh:
        value = tomllib.load(fh)['project']['entry-points']['mitsuba']['fakefur']
    assert ':' not in value  # a module, not a function
    code = ('import importlib, sys, mitsuba as mi\n'
            'mi.set_variant("scalar_rgb")\n'
            'mod = importlib.import_module(sys.argv[1])\n'
            'print(type(mi.load_dict({"type": "fakefur"})).__name__, mi.variant())\n'
            'mi.set_variant("llvm_ad_rgb")\n'
            'importlib.reload(mod)\n'
            'print(type(mi.load_dict({"type": "fakefur_strand", "tangents": sys.argv[2]}))'
            '.__name__, mi.variant())\n')
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        tangents = os.path.join(tmp, 't.npy')
        np.save(tangents, np.array([[0.0, 0.0, 1.0]], np.float32))
        r = run([sys.executable, '-c', code, value, tangents], cwd=tmp,
                env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.stdout.split('\n')[:2] == ['FakeFur scalar_rgb', 'FakeFurStrand llvm_ad_rgb']
