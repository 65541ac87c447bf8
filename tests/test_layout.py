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
            # ``from . import x`` imports the submodule x, not what the package's
            # __init__ holds; ``from .m import f`` imports module m
            subs = [f'{base}.{a.name}' for a in node.names]
            targets = subs if any(t in known for t in subs) else [base]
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


# -- the floors of docs/design-notes.md ----------------------------------------------

NOTES = os.path.join(ROOT, 'docs', 'design-notes.md')
FLOORS_HEADING = "## The package's floors and the scene path"


def drawn_floors(text=None):
    """{name: floor} from the drawing in docs/design-notes.md: lines ``floor N  a, b  ...``
    (names up to the first run of two spaces; a line of names alone carries on)."""
    text = text if text is not None else open(NOTES).read()
    section = text[text.index(FLOORS_HEADING):]
    section = section[:section.index('\n## ', 1)]
    out = {}
    for n, names in re.findall(r'^    floor (\d+) +(.+?)(?: {2,}|$)', section, re.M):
        for name in names.split(','):
            out[name.strip()] = int(n)
    return out


def floor_of(module, floors):
    """The floor of a dotted module name: its own, or its folder's (``model``,
    ``plugins``, ``fit``); ``fakefur_mi`` is the package's __init__ alone."""
    name = module if module == 'fakefur_mi' else module.removeprefix('fakefur_mi.')
    for candidate in sorted(floors, key=len, reverse=True):
        if name == candidate or (candidate != 'fakefur_mi' and name.startswith(candidate + '.')):
            return floors[candidate]
    return None


def upward_imports(g, floors):
    """(importer, imported) where a module imports one on a floor above its own."""
    return sorted((a, b) for a, deps in g.items() for b in deps
                  if floor_of(b, floors) > floor_of(a, floors))


def test_floor_check_finds_an_upward_import():
    """The reader and the check themselves, on a made-up drawing and graph."""
    text = ("## The package's floors and the scene path\n\n"
            "    floor 2   cli, fit          the top\n"
            "    floor 1   load\n"
            "    floor 0   params            the bottom\n\n## next\n")
    floors = drawn_floors(text)
    assert floors == {'cli': 2, 'fit': 2, 'load': 1, 'params': 0}
    assert floor_of('fakefur_mi.fit.loop', floors) == 2
    g = {'fakefur_mi.load': {'fakefur_mi.params', 'fakefur_mi.fit.run'},
         'fakefur_mi.cli': {'fakefur_mi.load'}}
    assert upward_imports(g, floors) == [('fakefur_mi.load', 'fakefur_mi.fit.run')]


def test_every_module_is_on_a_floor_and_imports_none_above_it():
    floors = drawn_floors()
    g = graph()
    assert [m for m in g if floor_of(m, floors) is None] == []
    assert upward_imports(g, floors) == []


def test_the_fit_package_imports_in_the_order_it_lists():
    """fakefur_mi/fit/__init__.py lists its modules; each imports only those above it."""
    doc = open(os.path.join(PACKAGE, 'fit', '__init__.py')).read()
    order = ['fakefur_mi.fit.' + m for m in re.findall(r'^- :mod:`\.(\w+)`', doc, re.M)]
    g = graph()
    assert set(order) == {m for m in g if m.startswith('fakefur_mi.fit.')}
    for i, m in enumerate(order):
        assert {d for d in g[m] if d.startswith('fakefur_mi.fit.')} <= set(order[:i]), m


# -- the scene path --------------------------------------------------------------------

PATH_FLOORS = range(4, 10)  # the path's own modules: from the preparation up to the command


def module_entries(calls):
    """{module: entries}: a call into a module from another (consecutive calls into one
    module are one entry) in a list of (caller module, callee module)."""
    out, last = {}, None
    for caller, callee in calls:
        if caller == callee:
            continue
        if callee != last:
            out[callee] = out.get(callee, 0) + 1
        last = callee
    return out


def test_entry_count_counts_runs_not_calls():
    calls = [('cli', 'scene'), ('scene', 'load'), ('load', 'mesh'), ('load', 'mesh'),
             ('load', 'curvature'), ('curvature', 'mesh'), ('load', 'load')]
    assert module_entries(calls) == {'scene': 1, 'load': 1, 'mesh': 2, 'curvature': 1}


def scene_path(argv, monkeypatch):
    """[(caller module, callee module)] of the calls between the package's modules
    that ``fakefur`` ARGV makes from its command's function (``cli.cmd_render``) until
    its render would start (import-time code apart)."""
    import sys
    from fakefur_mi import cli, scene

    reached = []

    def stop(*args, **kwargs):  # where the render would start: the path ends there
        reached.append(True)
        raise RuntimeError('the scene path ends here')

    monkeypatch.setattr(scene, 'render_passes', stop)

    def module(code):
        f = code.co_filename
        if not f.startswith(PACKAGE + os.sep):
            return None
        return os.path.relpath(f, ROOT)[:-3].replace(os.sep, '.').removesuffix('.__init__')

    calls, started = [], []

    def profile(frame, event, arg):
        if event != 'call' or frame.f_code.co_name == '<module>' or reached:
            return
        # from the command's own function on (its parsing apart)
        if not started and frame.f_code.co_name.startswith('cmd_'):
            started.append(frame.f_code.co_name)
        if not started:
            return
        callee = module(frame.f_code)
        if callee is None:
            return
        back = frame.f_back
        while back is not None and module(back.f_code) is None:
            back = back.f_back
        if back is not None:
            calls.append((module(back.f_code), callee))

    sys.setprofile(profile)
    try:
        cli.main(argv)
    finally:
        sys.setprofile(None)
    assert reached, 'the command did not reach its render'
    return calls


COW = os.path.join(ROOT, 'tests', 'data', 'cow.obj')


@pytest.mark.parametrize('coat', ['curved, shell', 'hybrid'])
def test_the_scene_path_enters_each_of_its_modules_at_most_twice(coat, tmp_path, monkeypatch):
    """From ``fakefur render`` to the BSDF, on a mesh the project did not make (the cow)
    with a curved coat under the fur layer, and with the hybrid: each module of the
    path's own floors (PATH_FLOORS of docs/design-notes.md) is entered at most twice."""
    flags = ''.join(f'<boolean name="{f.strip()}" value="true"/>' for f in coat.split(','))
    scene = tmp_path / 'cow.xml'
    scene.write_text(f'''<scene version="3.0.0">
    <integrator type="path"/>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, 0.3, 2.5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film>
    </sensor>
    <shape type="obj">
        <string name="filename" value="{COW}"/>
        <bsdf type="fakefur">
            <float name="density" value="2000"/><float name="length" value="0.02"/>
            <float name="radius_base" value="2e-4"/><float name="radius_tip" value="1e-4"/>
            <string name="tangent_space" value="comb"/><vector name="tangent" value="0, -1, 0"/>
            {flags}
        </bsdf>
    </shape>
    <emitter type="constant"/>
</scene>''')
    calls = scene_path(['render', str(scene), '--variant', 'llvm_ad_rgb', '-o',
                        str(tmp_path / 'out.exr')], monkeypatch)
    floors = drawn_floors()
    entries = module_entries(calls)
    print(entries)
    on_path = {m: n for m, n in entries.items() if floor_of(m, floors) in PATH_FLOORS}
    assert 'fakefur_mi.load' in on_path  # the path went through the loaders
    assert {m: n for m, n in on_path.items() if n > 2} == {}
