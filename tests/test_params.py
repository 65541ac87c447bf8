"""One parameter table: params.py, the plugin's documentation block and the README agree.

Every parameter the BSDF takes appears in the doc block (fakefur_mi/plugins/fakefur.py)
and in the README's table with the default that params.py gives it; the doc block's
XML example and its dict twin are the same BSDF; the fit moves each parameter the
way params.py says.
"""

import os
import re

import numpy as np
import pytest

import fakefur_mi.plugins.fakefur as plugin
from fakefur_mi import params as P

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def doc_entries():
    """{name: default text} from the plugin's pluginparameters block."""
    doc = plugin.__doc__
    block = doc[doc.index('.. pluginparameters::'):doc.index("Goldman's *Fake Fur Rendering*")]
    out = {}
    for entry in re.split(r'\n \* - ', block)[1:]:
        names = [n.strip() for n in entry.splitlines()[0].split(',')]
        text = ' '.join(line.strip() for line in entry.splitlines()[1:])
        m = re.search(r'\(Default: (.+?)\)(?:\s*-|\s*$)', text)
        assert m, f'no default for {names}'
        defaults = [m.group(1)] if len(names) == 1 else m.group(1).split(', ')
        assert len(defaults) == len(names), (names, m.group(1))
        out.update(zip(names, defaults))
    return out


def readme_entries():
    text = open(os.path.join(ROOT, 'README.md')).read()
    start = text.index('| name | type | default | meaning |')
    rows = text[start:].split('\n\n')[0].splitlines()[2:]
    out = {}
    for row in rows:
        cells = [c.strip() for c in row.strip('|').split('|')]
        names = re.findall(r'`(\w+)`', cells[0])
        defaults = [cells[2]] if len(names) == 1 else cells[2].split(', ')
        assert len(defaults) == len(names), row
        out.update(zip(names, defaults))
    return out


@pytest.mark.parametrize('where', ['doc block', 'README'])
def test_tables_agree_with_params(where):
    entries = doc_entries() if where == 'doc block' else readme_entries()
    assert set(entries) == set(P.ALL_PARAMS), set(entries) ^ set(P.ALL_PARAMS)
    for name, text in entries.items():
        assert text == P.default_text(name), (where, name, text, P.default_text(name))


def test_ranges_are_in_the_docs():
    """A bounded parameter's range, as params.py states it, is in both tables."""
    doc = plugin.__doc__
    readme = open(os.path.join(ROOT, 'README.md')).read()
    for name, p in P.FLOAT_PARAMS.items():
        if p.lo is not None and p.hi is not None:
            rng = f'in [{p.lo:g}, {p.hi:g}]'
            assert rng in p.doc, name
            assert rng in doc and rng in readme, name


def test_doc_example_xml_and_dict_agree(variant_llvm_ad_rgb):
    import mitsuba as mi
    doc = plugin.__doc__
    xml = doc[doc.index('<bsdf type="fakefur">'):doc.index('</bsdf>') + len('</bsdf>')]
    xml = xml.replace('<bsdf type="fakefur">', '<bsdf version="3.0.0" type="fakefur">')
    code = doc[doc.index('.. code-tab:: python') + len('.. code-tab:: python'):]
    as_dict = eval('{' + code.strip().rstrip('"') + '}')
    a, b = mi.traverse(mi.load_string(xml)), mi.traverse(mi.load_dict(as_dict))
    assert set(a.keys()) == set(b.keys())
    for k in a.keys():
        assert np.allclose(np.array(a[k]), np.array(b[k]), atol=1e-6), k


def reference_generator():
    """docs/make_plugin_reference.py as a module (it lists the plugin files, PLUGINS)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        'make_plugin_reference', os.path.join(ROOT, 'docs', 'make_plugin_reference.py'))
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    return gen


PLUGIN_FILES = reference_generator().PLUGINS


def doc_examples(name):
    """(XML text, dict) of the example in plugin ``name``'s doc block (its code tabs)."""
    import ast
    path = os.path.join(ROOT, 'fakefur_mi', 'plugins', f'{name}.py')
    doc = ast.get_docstring(ast.parse(open(path).read()), clean=False)
    tabs = re.split(r'\n    \.\. code-tab:: (\w+)\n(?:\s+:name: \w+\n)?', doc)
    code = dict(zip(tabs[1::2], tabs[2::2]))
    xml = '\n'.join(line[8:] for line in code['xml'].rstrip().splitlines())
    xml = re.sub(r'^<(\w+) ', r'<\1 version="3.0.0" ', xml.strip(), count=1)
    d = eval('{' + code['python'].strip() + '}')
    return xml, (d if 'type' in d else next(iter(d.values())))


def test_the_doc_example_reader_reads_each_form():
    """doc_examples itself, on the two forms a block's dict takes: the object's own
    entries, and one named entry."""
    xml, d = doc_examples('fakefur_shell')
    assert xml.startswith('<shape version="3.0.0" type="sphere">') and d['type'] == 'sphere'
    xml, d = doc_examples('fakefur_strand')
    assert d['type'] == 'linearcurve' and d['bsdf']['type'] == 'fakefur_strand'


@pytest.mark.parametrize('name', PLUGIN_FILES)
def test_every_plugins_doc_example_loads_the_same_from_xml_and_dict(name, tmp_path,
                                                                     variant_llvm_ad_rgb):
    """The XML and the dict of each plugin's doc block (fakefur_mi/plugins/*.py, what
    docs/plugins.md shows) load, and give the same parameters."""
    import mitsuba as mi
    xml, d = doc_examples(name)
    # the files an example names, made in tmp_path and named by their full paths
    np.savetxt(tmp_path / 'strands.txt', [[0, 0, 0, 1e-3], [0, 0, 0.1, 1e-3]])
    np.save(tmp_path / 'strands_tangents.npy', np.array([[0.0, 0.0, 1.0]], np.float32))
    for f in ('strands.txt', 'strands_tangents.npy'):
        xml = xml.replace(f'"{f}"', f'"{tmp_path / f}"')
        d = eval(repr(d).replace(f"'{f}'", repr(str(tmp_path / f))))
    a, b = mi.traverse(mi.load_string(xml)), mi.traverse(mi.load_dict(d))
    assert set(a.keys()) == set(b.keys())
    for k in a.keys():
        x, y = (getattr(v, 'matrix', v) for v in (a[k], b[k]))  # a transform's matrix
        assert np.allclose(np.array(x), np.array(y), atol=1e-6), k


def test_fit_transforms_come_from_params():
    from fakefur_mi.fit.problem import FITTABLE, Latent
    import drjit as dr
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    assert set(FITTABLE) == set(P.COLOR_PARAMS) | set(P.FLOAT_PARAMS)
    for name, p in P.FLOAT_PARAMS.items():
        lat = Latent(name, 'k', mi.Float(2.0))
        assert lat.kind == p.fit, name
        u = lat.project(mi.Float(1.7))
        back = float(dr.slice(lat.to_param(u)))
        if p.fit == 'log':  # positive, relative steps: the latent is the logarithm
            assert abs(float(dr.slice(lat.init)) - np.log(2.0)) < 1e-6 and back > 0
        elif p.fit == 'unit':
            assert back == 1.0  # clamped to [0, 1]
        else:  # clamped to its range, where it has one
            lo = -np.inf if p.lo is None else p.lo
            hi = np.inf if p.hi is None else p.hi
            assert back == pytest.approx(min(max(1.7, lo), hi))
            assert float(dr.slice(lat.project(mi.Float(1e3)))) == pytest.approx(min(1e3, hi))


def test_plugin_reference_is_generated_from_the_doc_blocks():
    """docs/plugins.md is what docs/make_plugin_reference.py makes from the plugins' doc
    blocks now (so it follows them, and through them params.py), with every parameter
    of params.py in the fakefur section."""
    text = reference_generator().page()
    assert open(os.path.join(ROOT, 'docs', 'plugins.md')).read() == text
    start = text.index('## Fake fur (`fakefur`)')
    section = text[start:text.index('\n## ', start)]
    rows = [line for line in section.splitlines() if line.startswith('| `')]
    names = {n for row in rows for n in re.findall(r'`(\w+)`', row.split(' | ')[0])}
    assert names == set(P.ALL_PARAMS), names ^ set(P.ALL_PARAMS)
    for row in rows:
        for name in re.findall(r'`(\w+)`', row.split(' | ')[0]):
            assert P.default_text(name) in row, (name, row)
