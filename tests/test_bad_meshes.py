"""Meshes as one finds them: degenerate and repeated faces, NaNs, empty files, meshes
of no area, no UVs. Each gets one line that names the mesh and the problem, or a
warning and a repaired result, from ``comb``, ``render``, the view's loader and the
layer; Mitsuba's own log goes to stderr without colour codes."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from fakefur_mi.comb import CombError, comb_field, read_mesh, usable_faces

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COW = os.path.join(ROOT, 'tests', 'data', 'cow.obj')


def fakefur(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def write_obj(path, v, f):
    with open(path, 'w') as fh:
        fh.writelines(f'v {x:.9g} {y:.9g} {z:.9g}\n' for x, y, z in v)
        fh.writelines(f'f {a + 1} {b + 1} {c + 1}\n' for a, b, c in f)


@pytest.fixture(scope='module')
def cow(variant_scalar_rgb_module):
    return read_mesh(COW)[:2]


@pytest.fixture(scope='module')
def variant_scalar_rgb_module():
    import mitsuba as mi
    mi.set_variant('scalar_rgb')


def test_usable_faces_drops_degenerate_and_repeated_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [1, 1, 0]], np.float64)
    f = np.array([[0, 1, 2], [0, 1, 3], [2, 1, 0], [1, 4, 2], [1, 1, 2]])
    kept, dropped = usable_faces(v, f)
    # [0, 1, 3] is collinear, [2, 1, 0] repeats [0, 1, 2], [1, 1, 2] repeats a corner
    assert kept.tolist() == [[0, 1, 2], [1, 4, 2]] and dropped == 3


def test_a_zero_area_face_is_passed_over_not_smeared_as_nan(cow):
    """One face of the cow squashed to a line (its third corner moved onto its first
    edge): the field is still unit, finite and lifted by the angle, everywhere; before,
    the solver's NaNs reached every vertex."""
    v, f = (a.copy() for a in cow)
    a, b, c = f[10]
    v[c] = 0.5 * (v[a] + v[b])
    hair, normals = comb_field(v, f, lift=20.0)
    assert np.all(np.isfinite(hair)) and np.all(np.isfinite(normals))
    assert np.allclose(np.linalg.norm(hair, axis=1), 1.0, atol=1e-6)
    assert np.allclose(np.sum(hair * normals, axis=1), np.sin(np.radians(20.0)), atol=1e-6)


def test_a_repeated_face_is_passed_over(cow):
    """The cow with its first triangle listed again (another corner first): geometry
    central refused it as a duplicate edge; the field equals the clean mesh's."""
    v, f = cow
    clean = comb_field(v, f)[0]
    f2 = np.vstack([f, f[:1, [1, 2, 0]]])
    assert np.allclose(comb_field(v, f2)[0], clean, atol=1e-9)


@pytest.mark.parametrize('case, words', [
    ('nan', ['not finite numbers', 'vertex 5']),
    ('all degenerate', ['no triangle of non-zero area', 'all 2']),
    ('out of range', ['name vertices from 0 to 9', 'it has 4']),
])
def test_bad_arrays_get_one_line(case, words):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float64)
    f = np.array([[0, 1, 2], [1, 3, 2]])
    if case == 'nan':
        v = np.vstack([v, [[0, 0, 1], [np.nan, 0, 0]]])
    elif case == 'all degenerate':
        v[:, 1] = 0.0
    else:
        f = np.array([[0, 1, 2], [1, 9, 2]])
    with pytest.raises(CombError) as e:
        comb_field(v, f)
    assert '\n' not in str(e.value)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_comb_command_on_bad_meshes(tmp_path):
    """The comb command: an empty file and a mesh of no area each get one line naming the
    mesh; a mesh with a degenerate face gets a warning and a field; Mitsuba's own
    warnings go to stderr, without colour codes, and none to stdout."""
    empty = tmp_path / 'empty.obj'
    empty.write_text('')
    r = fakefur('comb', str(empty), '-o', str(tmp_path / 'o.ply'))
    assert r.returncode == 2 and r.stderr.strip() == f'fakefur: error: mesh "{empty}" is empty'
    flat = tmp_path / 'flat.obj'
    write_obj(flat, [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    r = fakefur('comb', str(flat), '-o', str(tmp_path / 'o.ply'))
    lines = [l for l in r.stderr.splitlines() if l.startswith('fakefur')]
    assert r.returncode == 2 and lines == [
        f'fakefur: error: mesh "{flat}": the mesh has no triangle of non-zero area (all 1 '
        'are degenerate or repeated)']
    assert r.stdout == '' and '\x1b[' not in r.stderr  # Mitsuba's warning, plain
    assert 'WARN' in r.stderr  # (its vertex normals)
    v, f = read_mesh(COW)[:2]
    v = v.copy()
    v[f[10, 2]] = 0.5 * (v[f[10, 0]] + v[f[10, 1]])
    squashed = tmp_path / 'squashed.obj'
    write_obj(squashed, v, f)
    out = tmp_path / 'combed.ply'
    r = fakefur('comb', str(squashed), '-o', str(out))
    assert r.returncode == 0, r.stderr
    assert re.search(r'fakefur: warning: 1 of the \d+ triangles of ".*squashed.obj" are '
                     r'degenerate or repeated', r.stderr), r.stderr
    assert out.exists() and r.stdout == ''


def test_render_refuses_a_furred_mesh_of_no_area(tmp_path):
    """A furred mesh whose faces are all degenerate rendered an empty image with exit
    status 0: now one line naming the shape, with or without the layer."""
    flat = tmp_path / 'flat.obj'
    write_obj(flat, [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    for shell in ('false', 'true'):
        xml = tmp_path / f'scene_{shell}.xml'
        xml.write_text(f'''<scene version="3.0.0">
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="1, 0.3, 3" target="1, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
    </sensor>
    <shape type="obj" id="skin">
        <string name="filename" value="{flat}"/>
        <bsdf type="fakefur">
            <float name="length" value="0.1"/><float name="radius_base" value="1e-3"/>
            <float name="radius_tip" value="1e-3"/><boolean name="shell" value="{shell}"/>
        </bsdf>
    </shape>
</scene>''')
        r = fakefur('render', str(xml), '-o', str(tmp_path / 'r.exr'), '--spp', '1',
                    '--variant', 'llvm_ad_rgb')
        lines = [l for l in r.stderr.splitlines() if l.startswith('fakefur: error')]
        assert r.returncode == 2 and lines == [
            f'fakefur: error: "{xml}": the furred shape "skin" cannot show its coat: it has '
            'no area: all its 1 triangles are degenerate'], r.stderr
        assert not (tmp_path / 'r.exr').exists()


BAD_FILES = {   # name: (bytes, the shape or texture that reads it, what the line says)
    'empty.obj': (b'', 'obj', 'mesh "{path}" is empty'),
    'garbage.ply': (b'ply\nformat garbage\n', 'ply', 'invalid PLY header'),
    'truncated.png': (b'\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00', 'bitmap',
                      'image "{path}" cannot be read: a truncated or corrupt file, or not '
                      'an image'),
    'text.png': (b'not an image\n' * 3, 'bitmap', 'image "{path}" cannot be read'),
}


@pytest.mark.parametrize('name', list(BAD_FILES))
def test_render_names_a_bad_file_in_one_line(tmp_path, name):
    """An empty mesh, a garbled one, a truncated or false image: one line of ours that
    names the file and says what is wrong with it (not Mitsuba's '[MemoryMappedFile]
    Could not map' or libpng's bytes), and nothing written."""
    data, kind, words = BAD_FILES[name]
    path = tmp_path / name
    path.write_bytes(data)
    if kind == 'bitmap':
        shape = ('<shape type="sphere"><bsdf type="fakefur"><texture type="bitmap" '
                 f'name="hair_color">\n<string name="filename" value="{path}"/></texture>'
                 '</bsdf></shape>')
    else:
        shape = (f'<shape type="{kind}"><string name="filename" value="{path}"/>'
                 '<bsdf type="fakefur"/></shape>')
    xml = tmp_path / 'scene.xml'
    xml.write_text(f'<scene version="3.0.0">\n    {shape}\n</scene>\n')
    r = fakefur('render', str(xml), '-o', str(tmp_path / 'r.exr'), '--variant', 'scalar_rgb')
    lines = [l for l in r.stderr.splitlines() if l.startswith('fakefur: error')]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f'fakefur: error: cannot load "{xml}": ') and \
        words.format(path=path) in lines[0], lines[0]
    assert 'MemoryMappedFile' not in lines[0] and 'libpng' not in lines[0]
    assert 'Traceback' not in r.stderr and not (tmp_path / 'r.exr').exists()


def test_a_local_tangent_on_a_mesh_without_uvs_is_warned_about(capfd):
    """The default tangent_space "local" on the cow (no UVs) speckles: the package's
    loaders say so once per coat, naming the comb; a combed coat, or a mesh with UVs,
    gets no word."""
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi
    capfd.readouterr()
    fakefur_mi.load_dict({'type': 'scene',
                          'cow': {'type': 'obj', 'filename': COW, 'bsdf': {'type': 'fakefur'}},
                          'combed': {'type': 'obj', 'filename': COW,
                                     'bsdf': {'type': 'fakefur', 'tangent_space': 'comb'}},
                          'rug': {'type': 'rectangle', 'bsdf': {'type': 'fakefur'}}})
    out = capfd.readouterr()
    log = out.out + out.err
    assert log.count('has no UVs') == 1 and 'shape "cow" has no UVs' in log, log
    assert 'tangent_space "comb"' in log and 'fakefur comb MESH -o OUT.ply' in log
