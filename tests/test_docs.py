"""The documentation: a README for users, links that lead somewhere, generated pages that
are current, and every benchmark result owned by a benchmark that writes it."""

import importlib.util
import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAGES = ['README.md', 'CONTRIBUTING.md', 'CHANGELOG.md', 'benchmarks/README.md'] + sorted(
    os.path.join('docs', f) for f in os.listdir(os.path.join(ROOT, 'docs')) if f.endswith('.md'))


def generator(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, 'docs', f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def relative_links(page):
    """(target, line) of every relative link of a Markdown page, anchors kept (a link
    within the page is '#anchor')."""
    for i, line in enumerate(open(os.path.join(ROOT, page)).read().splitlines(), 1):
        for target in re.findall(r'\]\(([^)\s]+)\)', line):
            if not target.startswith(('http:', 'https:', 'mailto:')):
                yield target, i


def links(page):
    """(target, line) of every relative link of a Markdown page to another file,
    anchors dropped."""
    return [(t.split('#')[0], i) for t, i in relative_links(page) if not t.startswith('#')]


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


# -- references to headings: Markdown anchors and "see DOC, "Heading"" mentions ----------

def slug(heading):
    """GitHub's anchor for a heading: lower case, Markdown's marks and punctuation
    dropped, spaces as hyphens."""
    text = re.sub(r'[`*_]|\[([^\]]*)\]\([^)]*\)', r'\1', heading).strip().lower()
    return re.sub(r'[^\w\- ]', '', text).replace(' ', '-')


def headings(path, run_in=False):
    """The headings of a Markdown file, as written (without the #s); with ``run_in``
    also the run-in heads that name a paragraph (``**Lights.** ...``, ``- *Name* ...``)."""
    out, fenced = [], False
    for line in open(path).read().splitlines():
        if line.startswith('```'):
            fenced = not fenced
        elif not fenced and re.match(r'#{1,6} ', line):
            out.append(line.lstrip('#').strip())
        elif not fenced and run_in:
            out += re.findall(r'^(?:- )?\*\*?([^*]+)\*', line)
    return out


def missing_anchors(page):
    """(target#anchor, line) of the page's links to a heading that its file lacks."""
    out = []
    base = os.path.dirname(os.path.join(ROOT, page))
    for target, i in relative_links(page):
        if '#' not in target:
            continue
        path, anchor = target.split('#', 1)
        path = os.path.join(base, path) if path else os.path.join(ROOT, page)
        if path.endswith('.md') and os.path.isfile(path) and \
                anchor not in {slug(h) for h in headings(path)}:
            out.append((target, i))
    return out


# a mention: README, "Heading" / MODEL.md, "Heading" / docs/user-guide.md "Heading"
MENTION = re.compile(r'\b(README|(?:docs/)?[A-Za-z-]+\.md),? (?:section )?"([^"]{3,100})"')


def mention_file(name):
    for candidate in (name if name.endswith('.md') else name + '.md',
                      os.path.join('docs', os.path.basename(name))):
        if os.path.isfile(os.path.join(ROOT, candidate)):
            return os.path.join(ROOT, candidate)
    return None


def missing_mentions(path):
    """(doc, heading) of the mentions in a file (comments and docstrings joined across
    their line breaks) of a heading that the document does not have."""
    text = re.sub(r'\s*\n\s*(?:#+ |// |\* )?', ' ', open(path).read())
    out = []
    for doc, heading in MENTION.findall(text):
        target = mention_file(doc)
        heading = re.sub(r'\s+', ' ', heading)
        if target is None or not any(h.lower().startswith(heading.lower())
                                     for h in headings(target, run_in=True)):
            out.append((doc, heading))
    return out


def sources():
    return [p for p in tracked('.') if p.endswith(('.py', '.md', '.xml', '.toml', '.sh'))
            and not p.startswith(('benchmarks/results/', 'docs/benchmarks.md'))
            and p != 'tests/test_docs.py']  # its own examples


@pytest.mark.parametrize('page', PAGES)
def test_anchors_lead_to_headings(page):
    assert missing_anchors(page) == []


def test_mentions_of_a_heading_name_one_that_exists():
    missing = {p: m for p in sources() if (m := missing_mentions(os.path.join(ROOT, p)))}
    assert missing == {}


def test_heading_checks_find_what_is_not_there(tmp_path, monkeypatch):
    (tmp_path / 'a.md').write_text('# A\n\n## The `fit` command: options\n\nsee [x](a.md#the-fit-'
                                   'command-options), [y](#nowhere), [z](a.md#a)\n')
    monkeypatch.setattr(sys.modules[__name__], 'ROOT', str(tmp_path))
    assert [t for t, _ in missing_anchors('a.md')] == ['#nowhere']
    (tmp_path / 'b.py').write_text('# as in a.md, "The `fit`\n# command" and a.md, "Lights"; '
                                   'a.md, "Run in"\n')
    assert missing_mentions(str(tmp_path / 'b.py')) == [('a.md', 'Lights'), ('a.md', 'Run in')]
    (tmp_path / 'a.md').write_text('# A\n\n**Lights.** Two.\n\n- *Run in* heads\n')
    assert missing_mentions(str(tmp_path / 'b.py')) == [('a.md', 'The `fit` command')]


def suite_times(text):
    """The whole suite's and the quick tier's minutes that a page quotes."""
    whole = re.findall(r'(\d+(?:\.\d+)?) min(?:utes)?(?: alone)? on 2 cores', text)
    quick = re.findall(r'quick tier[^\n]*?(\d+(?:\.\d+)?) min', text)
    return frozenset(whole), frozenset(quick)


def test_the_pages_quote_one_suite_time():
    pages = ['README.md', 'CONTRIBUTING.md', os.path.join('docs', 'testing.md')]
    got = {p: suite_times(open(os.path.join(ROOT, p)).read()) for p in pages}
    assert all(len(w) == 1 and len(q) == 1 for w, q in got.values()), got
    assert len({w for w, _ in got.values()}) == 1 and len({q for _, q in got.values()}) == 1, got


def test_the_changelog_goes_by_version():
    """Its sections are versions, newest first, the first one fakefur_mi.__version__ (a
    .dev0 one "unreleased"); pyproject.toml and CITATION.cff do not write it again."""
    import fakefur_mi
    text = open(os.path.join(ROOT, 'CHANGELOG.md')).read()
    versions = re.findall(r'^## (\d+)\.(\d+)\.(\d+) \(([^)]*)\)$', text, flags=re.M)
    assert len(versions) == len(re.findall(r'^## ', text, flags=re.M)) >= 2
    numbers = [tuple(map(int, v[:3])) for v in versions]
    assert numbers == sorted(numbers, reverse=True)
    base, _, dev = fakefur_mi.__version__.partition('.dev')
    assert '.'.join(versions[0][:3]) == base
    assert (versions[0][3] == 'unreleased') == bool(dev)
    assert not re.search(r'^version = "', open(os.path.join(ROOT, 'pyproject.toml')).read(),
                         re.M)
    assert not re.search(r'^version:', open(os.path.join(ROOT, 'CITATION.cff')).read(), re.M)


def cut_sentences(page):
    """Paragraphs that a cut left behind: one ending with a colon before nothing it
    introduces (a heading, "See ...", the end), or one starting mid-sentence (a word in
    lower case, not after a formula or code block that it goes on from)."""
    text = re.sub(r'```.*?```', '```', open(os.path.join(ROOT, page)).read(), flags=re.S)
    blocks = [b for b in re.split(r'\n\s*\n', text) if b.strip()]
    out = []
    for before, block, after in zip([''] + blocks, blocks, blocks[1:] + ['']):
        if block.startswith(('    ', '|', '- ', '* ', '#', '![', '<', '```', '>')) or \
                re.match(r'\d+\. ', block):
            continue
        if block.rstrip().endswith(':') and (not after or after.startswith(('#', 'See '))):
            out.append(block.strip()[-60:])
        elif re.match(r'[a-z]+[ ,.;:]', block) and \
                not before.startswith(('    ', '```', '- ', '* ')):
            out.append(block.strip()[:60])
    return out


@pytest.mark.parametrize('page', [p for p in PAGES if p != os.path.join('docs', 'benchmarks.md')])
def test_no_sentence_is_cut_off(page):  # (docs/benchmarks.md: the results as written)
    assert cut_sentences(page) == []
