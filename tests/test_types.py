"""The package's types: every function annotated, FurParams typed, the checker clean.

The count is read from the source with ``ast`` (every function and method, nested ones
and private ones too, each parameter but ``self`` / ``cls`` and the return); the
checker is mypy with the settings of ``pyproject.toml`` (``[tool.mypy]``), which reads
Mitsuba and Dr.Jit as Any (``typings/``: their classes depend on the variant set).
"""

import ast
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def unannotated(source, name='<source>'):
    """[(name:line, function)] of the functions in ``source`` with a parameter (other
    than self / cls) or the return left unannotated, and the number of functions."""
    missing, count = [], 0
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        count += 1
        a = node.args
        params = a.posonlyargs + a.args + a.kwonlyargs
        params = [p for i, p in enumerate(params)
                  if not (i == 0 and p.arg in ('self', 'cls'))]
        params += [p for p in (a.vararg, a.kwarg) if p is not None]
        if node.returns is None or any(p.annotation is None for p in params):
            missing.append((f'{name}:{node.lineno}', node.name))
    return missing, count


def test_the_counter_finds_an_unannotated_function():
    """The counter itself, on made-up source: a return, a parameter, *args, a nested
    function and a method are each caught; self needs no annotation."""
    src = ('def good(x: int, *a: int, **k: str) -> int:\n    return x\n'
           'def no_return(x: int):\n    pass\n'
           'def no_param(x) -> None:\n    pass\n'
           'def no_star(*a) -> None:\n    pass\n'
           'class C:\n    def m(self, y: int) -> int:\n        return y\n'
           '    def bad(self, y) -> int:\n        def inner(z):\n            return z\n'
           '        return y\n')
    missing, count = unannotated(src)
    assert count == 7
    assert [f for _, f in missing] == ['no_return', 'no_param', 'no_star', 'bad', 'inner']


def test_every_function_of_the_package_is_annotated():
    from test_layout import modules  # every module of the package, by its path
    missing, total = [], 0
    for path in sorted(modules().values()):
        got, n = unannotated(open(path).read(), os.path.relpath(path, ROOT))
        missing += got
        total += n
    print(f'{total - len(missing)} of {total} functions annotated')
    assert total > 500 and missing == []


def test_furparams_fields_have_types_of_their_own():
    """No FurParams field is typed bare Any, ``tuple`` or ``list``: each names what it
    holds (the model's aliases Float, Spectrum, Vector, or a real type)."""
    from dataclasses import fields
    from fakefur_mi.model.core import FurParams
    bad = [(f.name, f.type) for f in fields(FurParams)
           if f.type in ('Any', 'Optional[Any]', 'tuple', 'list', 'Optional[tuple]',
                         'Optional[list]')]
    assert len(fields(FurParams)) > 25 and bad == []


def test_the_type_checker_is_clean():
    """mypy, run as CI runs it (``python -m mypy`` in the repository: its files and
    settings from pyproject.toml), finds no error."""
    r = subprocess.run([sys.executable, '-m', 'mypy', '--no-incremental'], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert 'No module named mypy' not in r.stderr, 'mypy is in the [test] extra: install it'
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert r.stdout.strip().startswith('Success: no issues found')
