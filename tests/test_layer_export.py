"""What the loaders grow, for Mitsuba's own loader: ``fakefur layer SCENE -o OUT.xml``
writes the scene as the package's loaders make it (its shells, curvature and the
hybrid's strands as files), and plain ``mi.load_file`` of what it wrote renders what
``fakefur_mi.load_file`` renders."""

import os
import subprocess
import sys

import mitsuba as mi
import numpy as np
import pytest

import fakefur_mi
from fakefur_mi.layer_export import write_layer_scene
from fakefur_mi.scene import SceneError, set_resolution, shipped_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SPHERE = '''<scene version="3.0.0">
    <!-- a furred ball -->
    <integrator type="path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, -3.2, 0" target="0, 0, 0" up="0, 0, 1"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/></film>
    </sensor>
    <shape type="sphere" id="ball">
        <transform name="to_world"><scale value="0.8"/></transform>
        <bsdf type="fakefur">
            <float name="density" value="$density"/>
            <float name="length" value="0.1"/>
            <float name="radius_base" value="1e-4"/>
            <float name="radius_tip" value="5e-5"/>
            <vector name="tangent" value="1, 1, 1"/>
            <boolean name="shell" value="true"/>
            <boolean name="curved" value="true"/>
        </bsdf>
    </shape>
    <emitter type="directional"><vector name="direction" value="1, 1, -1"/><rgb name="irradiance" value="2"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.3"/></emitter>
</scene>
'''


def images(scene_a, scene_b, res, spp):
    for s in (scene_a, scene_b):
        set_resolution(s, res)
    return [np.array(mi.render(s, spp=spp, seed=5), np.float64) for s in (scene_a, scene_b)]


@pytest.mark.parametrize('case', ['closeup', 'sphere'])
def test_plain_mitsuba_renders_the_written_layer(variant_llvm_ad_rgb, tmp_path, case, capfd):
    """The close-up (a mesh: shell per vertex, curvature and divergence as attributes)
    and a sphere (the grown sphere, constant curvature): mi.load_file of the written
    scene has the shell with its BSDF and volpath, says nothing about a missing layer,
    and renders the package loader's image of the source scene to float32 round-off."""
    if case == 'closeup':
        src, defines, res = shipped_scene('dachshund_closeup.xml'), {'density': '12'}, (40, 25)
    else:
        src, defines, res = str(tmp_path / 'ball.xml'), {'density': '41700'}, (32, 32)
        (tmp_path / 'ball.xml').write_text(SPHERE)
    out = tmp_path / 'out' / 'layered.xml'
    paths = write_layer_scene(src, str(out), defines)
    assert all(os.path.isfile(p) for p in paths)
    assert len(paths) == (3 if case == 'closeup' else 1)
    capfd.readouterr()
    plain = mi.load_file(str(out))  # no -D: the written defaults hold them
    assert 'asks for the fur layer' not in ''.join(capfd.readouterr())
    assert str(plain.integrator()).startswith('VolumetricSimplePathIntegrator')
    shells = [s for s in plain.shapes() if 'FakeFurShell' in str(s.bsdf())]
    assert len(shells) == 1
    ours = fakefur_mi.load_file(src, **defines)
    a, b = images(plain, ours, res, 8)
    assert a.mean() > 0.01
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5), np.abs(a - b).max()


@pytest.mark.parametrize('case', ['curved', 'hybrid'])
def test_plain_mitsuba_renders_what_the_loaders_grow_without_a_layer(variant_llvm_ad_rgb,
                                                                     tmp_path, case, capfd):
    """A sphere whose coat asks for ``curved`` alone (its curvature written as vectors)
    or for ``hybrid`` (its density the fakefur_hybrid texture, its strands a
    linearcurve file and their directions beside the scene, found from there when the
    scene loads from elsewhere): mi.load_file of what ``fakefur layer`` wrote renders
    the package loader's image to float32 round-off, keeps the scene's integrator and
    says nothing of a missing part."""
    flag = '<boolean name="shell" value="true"/>'
    text = SPHERE.replace(flag, '')
    if case == 'hybrid':
        text = text.replace('<boolean name="curved" value="true"/>',
                            '<boolean name="hybrid" value="true"/>')
    src = tmp_path / 'ball.xml'
    src.write_text(text)
    out = tmp_path / 'out' / 'written.xml'
    paths = write_layer_scene(str(src), str(out), {'density': '41700'})
    assert all(os.path.isfile(p) for p in paths)
    written = out.read_text()
    assert 'name="curved"' not in written and 'name="hybrid"' not in written
    if case == 'hybrid':
        assert len(paths) == 3  # the scene, the strands' curve file and their directions
        assert 'fakefur_hybrid' in written and 'fakefur_strand' in written
    else:
        assert len(paths) == 1 and 'name="curvature"' in written
    capfd.readouterr()
    plain = mi.load_file(str(out))
    said = ''.join(capfd.readouterr())
    assert 'asks for' not in said, said
    assert str(plain.integrator()).startswith('PathIntegrator')
    ours = fakefur_mi.load_file(str(src), density='41700')
    if case == 'hybrid':  # the strands are there, as many as the loaders grew
        count = [len([s for s in sc.shapes() if 'Curve' in s.class_name()])
                 for sc in (plain, ours)]
        assert count == [1, 1], count
    a, b = images(plain, ours, (32, 32), 8)
    assert a.mean() > 0.01
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5), np.abs(a - b).max()


def test_the_layer_command(tmp_path):
    """One line on success and for a scene without a layer to write; nothing half
    written."""
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))

    def run(*args):
        return subprocess.run([sys.executable, '-m', 'fakefur_mi.cli', 'layer', *args],
                              capture_output=True, text=True, env=env, timeout=300)
    (tmp_path / 'ball.xml').write_text(SPHERE)
    r = run(str(tmp_path / 'ball.xml'), '-D', 'density=41700', '-o', str(tmp_path / 'l.xml'),
            '--variant', 'llvm_ad_rgb')
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith('fakefur: what the loaders grow in ')
    assert (tmp_path / 'l.xml').exists()
    plain = SPHERE.replace('<boolean name="shell" value="true"/>', '').replace(
        '<boolean name="curved" value="true"/>', '')
    (tmp_path / 'plain.xml').write_text(plain)
    r = run(str(tmp_path / 'plain.xml'), '-D', 'density=1', '-o', str(tmp_path / 'p.xml'),
            '--variant', 'llvm_ad_rgb')
    lines = [l for l in r.stderr.splitlines() if l.startswith('fakefur: error')]
    assert r.returncode == 2 and lines == [
        f'fakefur: error: "{tmp_path / "plain.xml"}" has no coat with "shell", "curved" or '
        '"hybrid": there is nothing that Mitsuba\'s own loaders leave out'], r.stderr
    assert not (tmp_path / 'p.xml').exists()
    assert not [f for f in os.listdir(tmp_path) if f.startswith('.fakefur-')]


def test_a_missing_scene_is_one_line(variant_llvm_ad_rgb, tmp_path):
    with pytest.raises(SceneError, match='does not exist'):
        write_layer_scene(str(tmp_path / 'nope.xml'), str(tmp_path / 'o.xml'))


def test_a_removed_property_leaves_the_indentation_as_it_was():
    """xmlscene.remove_property (what ``fakefur layer`` drops of a coat): removing the
    last property gives its closing indentation to the one before; removing one in the
    middle or the only one leaves no blank line either."""
    from fakefur_mi import xmlscene
    import xml.etree.ElementTree as ET
    text = ('<bsdf type="fakefur">\n    <float name="a" value="1"/>\n'
            '    <float name="b" value="2"/>\n    <boolean name="c" value="true"/>\n</bsdf>')
    for name, left in (('c', 'ab'), ('b', 'ac'), ('a', 'bc')):
        el = ET.fromstring(text)
        xmlscene.remove_property(el, name)
        want = '<bsdf type="fakefur">\n' + ''.join(
            f'    <{"boolean" if n == "c" else "float"} name="{n}" '
            f'value="{dict(a=1, b=2, c="true")[n]}"/>\n' for n in left) + '</bsdf>'
        assert ET.tostring(el, encoding='unicode').replace(' />', '/>') == want, name
    el = ET.fromstring('<bsdf type="fakefur">\n    <float name="a" value="1"/>\n</bsdf>')
    xmlscene.remove_property(el, 'a')
    assert ET.tostring(el, encoding='unicode') == '<bsdf type="fakefur">\n</bsdf>'
