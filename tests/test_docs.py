"""The documentation: a README for users, links that lead somewhere, generated pages that
are current, and every benchmark result owned by a benchmark that writes it."""

import importlib.util
import os
import re
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAGES = ['README.md', 'CONTRIBUTING.md', 'CHANGELOG.md', 'benchmarks/README.md'] + sorted(
    os.path.join('docs', f) for f in os.listdir(os.path.join(ROOT, 'docs')) if f.endswith('.md'))


def generator(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, 'docs', f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def links(page):
    """(target, line) of every relative link of a Markdown page, anchors dropped."""
    out = []
    for i, line in enumerate(open(os.path.join(ROOT, page)).read().splitlines(), 1):
        for target in re.findall(r'\]\(([^)\s]+)\)', line):
            if not target.startswith(('http:', 'https:', '#', 'mailto:')):
                out.append((target.split('#')[0], i))
    return out


def test_readme_is_for_users():
    text = open(os.path.join(ROOT, 'README.md')).read()
    assert len(text.splitlines()) <= 300
    # the two commands first: set up and render, run the tests
    assert text.index('bash scripts/setup.sh && .venv/bin/fakefur render') < text.index('## ')
    assert text.index('.venv/bin/python -m pytest') < text.index('## ')


def test_ci_runs_the_readmes_test_command():
    ci = open(os.path.join(ROOT, '.ci', 'run')).read()
    assert '.venv/bin/python -m pytest' in ci and 'bash scripts/setup.sh' in ci


@pytest.mark.parametrize('page', PAGES)
def test_links_lead_to_files(page):
    base = os.path.dirname(os.path.join(ROOT, page))
    missing = [(t, i) for t, i in links(page) if not os.path.exists(os.path.join(base, t))]
    assert missing == []


def test_link_check_finds_a_broken_link(tmp_path):
    (tmp_path / 'p.md').write_text('see [a](nowhere.md) and [b](p.md#x)\n')
    got = [t for t, _ in links(str(tmp_path / 'p.md'))]
    assert got == ['nowhere.md', 'p.md']


def test_benchmark_pages_are_generated_from_the_results():
    gen = generator('make_benchmarks')
    for path, text in gen.pages().items():
        assert open(path).read() == text, f'{path} is stale: run docs/make_benchmarks.py'


def tracked(folder):
    out = subprocess.run(['git', 'ls-files', folder], cwd=ROOT, capture_output=True,
                         text=True).stdout.split()
    if not out:  # not a git checkout (an sdist): the files on disk
        out = [os.path.relpath(os.path.join(top, f), ROOT)
               for top, _, files in os.walk(os.path.join(ROOT, folder)) for f in files]
    return out


def test_every_result_has_its_benchmark_and_every_benchmark_its_results():
    gen = generator('make_benchmarks')
    owned = {name for group in gen.BENCHMARKS.values() for b in group for name in b.outputs}
    results = {os.path.basename(p) for p in tracked('benchmarks/results')}
    assert results == owned, (results - owned, owned - results)
    scripts = {b.script for group in gen.BENCHMARKS.values() for b in group}
    on_disk = {os.path.relpath(p, 'benchmarks') for p in tracked('benchmarks')
               if p.endswith('.py') and not p.startswith('benchmarks/results')}
    assert on_disk - {'common.py', 'cases.py'} == scripts

def test_readme_figures_come_from_results_files():
    """Every benchmark figure the README quotes links to a generated results file."""
    text = open(os.path.join(ROOT, 'README.md')).read()
    table = text[text.index('## Headline figures'):text.index('## Limitations')]
    rows = [line for line in table.splitlines() if line.startswith('| ') and '---' not in line]
    assert len(rows) > 5
    for row in rows[1:]:
        assert 'benchmarks/results/' in row, row
