"""The package's layout: no import circle, no module reading another's ``m_*`` members,
Goldman's core on its own, and no test-only helpers in the library.

Read from the source with ``ast`` (imports inside functions count too), so that a
circle that only closes when a function runs is found as well.
"""

import ast
import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, 'fakefur_mi')


def modules():
    """{dotted name: path} of every module of fakefur_mi."""
    out = {}
    for folder, _, files in os.walk(PACKAGE):
        for f in files:
            if f.endswith('.py'):
                path = os.path.join(folder, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, '.')
                out[rel.removesuffix('.__init__')] = path
    return out


def imports(name, path, known):
    """The fakefur_mi modules that module ``name`` imports, anywhere in it."""
    tree = ast.parse(open(path).read())
    package = name if path.endswith('__init__.py') else name.rsplit('.', 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parts = package.split('.')
                parts = parts[:len(parts) - node.level + 1]
                base = '.'.join(parts + ([base] if base else []))
            targets = [base] + [f'{base}.{a.name}' for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in known and t != name)
    return out


def graph():
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def cycles(g):
    """Every module that lies on an import circle, with one circle through it."""
    found = {}
    for start in g:
        stack = [(start, [start])]
        seen = set()
        while stack:
            node, path = stack.pop()
            for nxt in g[node]:
                if nxt == start:
                    found.setdefault(start, path + [start])
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
    return found


def test_cycle_finder_finds_a_circle():
    """The finder itself, on a made-up graph with one circle (a -> b -> c -> a)."""
    g = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}
    assert set(cycles(g)) == {'a', 'b', 'c'}
    assert cycles({'a': {'b'}, 'b': set()}) == {}


def test_no_import_circle():
    g = graph()
    # a package's __init__ is imported before its modules: only the modules' own
    # imports can close a circle
    g = {k: {m for m in v if not (k.startswith(m + '.'))} for k, v in g.items()}
    assert cycles(g) == {}


def test_core_stands_alone():
    """Goldman's core imports no other part of the model (nor anything of the package);
    each extension imports the core and the parts below it, never coat or layer."""
    g = graph()
    assert g['fakefur_mi.model.core'] == set()
    for part in ('curved', 'fibre', 'multiple', 'split'):
        deps = g[f'fakefur_mi.model.{part}']
        assert deps <= {'fakefur_mi.model.core', 'fakefur_mi.model.curved'}, (part, deps)
    assert 'fakefur_mi.model.coat' not in g['fakefur_mi.model.layer']


MEMBER = re.compile(r'(\w+(?:\(\))?)\.(m_\w+)')
OWN = re.compile(r'self\.(m_\w+)\s*(?::[^=]*)?=')


def foreign_members(path):
    """(line, text) where a file reads an ``m_*`` member that it does not set itself
    (``self.m_x = ...``): another class's private state."""
    text = open(path).read()
    own = set(OWN.findall(text))
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        code = line.split('#')[0]
        for who, member in MEMBER.findall(code):
            if who != 'self' and member not in own:
                out.append((i, line.strip()))
    return out


def test_member_check_finds_a_foreign_read(tmp_path):
    f = tmp_path / 'm.py'
    m = 'm_'  # not written out: this file's own check would find it
    f.write_text(f'class A:\n    def __init__(self):\n        self.{m}a = 1\n'
                 f'def g(coat, shell):\n    return coat.{m}textures, shell.{m}a\n')
    assert [line for line, _ in foreign_members(str(f))] == [5]
    assert len(foreign_members(str(f))) == 1  # shell.m_a is the file's own


@pytest.mark.parametrize('folder', ['fakefur_mi', 'tests', 'benchmarks', 'docs', 'scenes'])
def test_no_module_reads_anothers_members(folder):
    bad = []
    for top, _, files in os.walk(os.path.join(ROOT, folder)):
        for f in files:
            if f.endswith('.py'):
                path = os.path.join(top, f)
                bad += [(os.path.relpath(path, ROOT), *hit) for hit in foreign_members(path)]
    assert bad == []


def test_no_test_helpers_in_the_library():
    """The measurements on strands live with the tests (tests/measure.py)."""
    for name in ('outline_rays', 'strand_hits', 'layer_opacity', 'binned', 'measured_coverage',
                 'crossings'):
        for path in modules().values():
            assert f'def {name}(' not in open(path).read(), (name, path)
