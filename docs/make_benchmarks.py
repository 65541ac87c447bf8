"""docs/benchmarks.md and benchmarks/README.md from the benchmarks' own result files.

One table below names each benchmark: its group (headline, validation of the model and
of the strand references, one-off investigations of one design), its question, how long
a full run takes on the development machine, and the files it writes under
``benchmarks/results/``. docs/benchmarks.md is those files themselves, in that order
(their headings one level down, their pictures linked); benchmarks/README.md is the
table. tests/test_docs.py checks both are what this script makes now, and that every
result file belongs to a benchmark.

    .venv/bin/python docs/make_benchmarks.py            # writes both
    .venv/bin/python docs/make_benchmarks.py --check    # exit 1 if either is stale
"""

import argparse
import os
import re
import sys
from typing import NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, 'benchmarks', 'results')
DOC = os.path.join(ROOT, 'docs', 'benchmarks.md')
INDEX = os.path.join(ROOT, 'benchmarks', 'README.md')


class Benchmark(NamedTuple):
    script: str      # under benchmarks/
    question: str
    runtime: str     # a full run on the development machine (2 cores)
    outputs: tuple   # files under benchmarks/results/
    timing: str = ''  # what its times are of: TIMING's keys, '' where it times nothing


# How a benchmark's times were taken (issue 41): as a user's call runs them.
TIMING = {
    'traced': 'each render traces the plugins\' Python anew, as `fakefur render` and '
              '`mi.render` do (kernels from Dr.Jit\'s cache after a warm-up render)',
    'frozen': 'replays of a `dr.freeze` recording, as `fakefur view`\'s frames and the '
              'fit\'s steps run (the first calls record it)',
    'both': 'frozen and traced side by side',
}


GROUPS = {
    'Headline': 'what a user weighs: speed against error, cost, noise, memory, the live view',
    'Validation': 'checks of the model and of the strand references it is measured against',
    'Investigations': 'one-off studies of one design (the fur layer\'s cost, the hybrid\'s '
                      'seam); their findings are in docs/design-notes.md',
}

BENCHMARKS = {
    'Headline': [
        Benchmark('speed_vs_error.py', 'Fake fur, curved skin, the layer, the hybrid and '
                  'strands: error against render time on a sphere and the Dachshund; '
                  'density (to D A_h 8) and distance sweeps', '`--cases-only` 52 min, '
                  '`--sweeps-only` 47 min (measured; the sweeps beside the test suite)',
                  ('speed_vs_error.md', 'speed_vs_error.png', 'sweeps.md', 'sweeps.png',
                   'outline.png', 'sphere_fake.png', 'sphere_reference.png',
                   'dachshund_fake.png', 'dachshund_reference.png'), timing='traced'),
        Benchmark('multibounce.py', 'Fake fur against multi-bounce strands (fibre hair, '
                  'Mitsuba hair) and single-scattering strands: floors, equal-quality time, '
                  'memory', '35 min (measured)', ('multibounce.md', 'multibounce.png'),
                  timing='traced'),
        Benchmark('furnace.py', 'How much light a coat of non-absorbing hair returns, with '
                  'and without multiple scattering, and the layer\'s rim',
                  'about 10 min (estimated)', ('furnace.md',)),
        Benchmark('overhead.py', 'What fakefur costs against Mitsuba\'s diffuse BSDF on the '
                  'same sphere, each configuration in a fresh process; with a spread of hair '
                  'directions', '2.4 min (measured)', ('overhead.md',), timing='traced'),
        Benchmark('variance.py', 'Noise per sample against a diffuse dog of the same mean',
                  '0.5 min (measured)', ('variance.md',), timing='traced'),
        Benchmark('sampling.py', 'Does the highlight sampling pay off? Error at equal spp '
                  'against cosine sampling', '0.3 min (measured)', ('sampling.md',), timing='traced'),
        Benchmark('strand_scale.py', 'How many explicit strands fit: grow, write, load and '
                  'render a full coat on the Dachshund', '0.6 min (measured)',
                  ('strand_scale.md',), timing='traced'),
        Benchmark('view.py', '`fakefur view` in a real page (headless Chromium): first frame, '
                  'slider to frame, orbit frame rate; `--scene` for the close-up with the '
                  'layer and for a third-party mesh (benchmarks/scenes/cow.xml, '
                  'cow_layer.xml, `--res 320x240`)', '0.7 min; with a layer 1.3 min (measured)',
                  ('view_dachshund_fig4.md', 'view_dachshund_closeup.md', 'view_cow.md',
                   'view_cow_layer.md'), timing='frozen'),
        Benchmark('layer_meshes.py', 'The fur layer\'s cost per sample against the coat '
                  'alone on meshes coarse and fine against the hair (the cow, the Dachshund, '
                  'the Dachshund split 4x and 16x)', '5 min (measured)', ('layer_meshes.md',), timing='traced'),
        Benchmark('crowd.py', 'A hundred and one Dachshunds: fake fur (with and without '
                  'the layer), the hybrid, strands grown per dog and one groom instanced, '
                  'for 1, 4, 16 and 101 dogs: memory, set-up, render, the strands\' memory '
                  'cap, error against strands; a coat per dog against one coat',
                  '28 min; `--errors-only` 3 min (measured)',
                  ('crowd.md', 'crowd.png', 'crowd_render.png'), timing='traced'),
        Benchmark('real_coat.py', 'One Dachshund at the hair densities quoted for dogs '
                  '(2,325 and 9,000 hairs per cm^2) with measured hair radii: fake fur '
                  'against strands, memory, set-up, render and error', '7 min (measured)',
                  ('real_coat.md',)),
        Benchmark('real_coat_speed.py', 'Speed against error at a real density: the time '
                  'fake fur, curved skin, the layer and strands need, from the scene dict, '
                  'to come within 2.0 mean CIEDE2000 of the converged strands over the dog '
                  '(1.2 in the interior), with peak memory', '4.5 min (measured)',
                  ('real_coat_speed.md',), timing='traced'),
        Benchmark('fit_step.py', 'What a fit\'s step costs frozen (dr.freeze) and traced, '
                  'at 32x32 and 277x277', '1 min (measured)', ('fit_step.md',), timing='both'),
        Benchmark('fit_calibration.py', 'Does the fit\'s report tell the truth? Random coats '
                  'fitted on a sphere and the third-party cow: how often the reported 3-sigma '
                  'intervals cover the truth, the fitted coat\'s error against the true one\'s, '
                  'the report\'s share of the time; `--scan`: a two-view fit of the cow at '
                  '320x240 against the loop alone', '11 min; `--scan` about 10 min (measured)',
                  ('fit_calibration.md', 'fit_scan.md'), timing='frozen'),
        Benchmark('fit_to_strands.py', 'Fake fur fitted to strand renders in one view and '
                  'light, checked in others (`--reference fibre`, `hair`: multi-bounce)',
                  'about 15 min a reference (estimated)',
                  ('fit_to_strands.md', 'fit_to_strands.png', 'fit_to_strands_fibre.md',
                   'fit_to_strands_fibre.png', 'fit_to_strands_hair.md',
                   'fit_to_strands_hair.png'), timing='frozen'),
    ],
    'Validation': [
        Benchmark('validation/opacity.py', 'MODEL.md\'s opacity alpha(E) against the coverage '
                  'of strands on a flat patch', 'about 2 min (estimated)', ('opacity.png',)),
        Benchmark('validation/curve_coverage.py', 'How many of the strand references\' hairs '
                  'Mitsuba\'s rays meet, against their geometry', 'about 5 min (estimated)',
                  ('curve_coverage.md',)),
        Benchmark('validation/outline_coverage.py', 'The fur layer\'s coverage past the '
                  'outline against strands, sphere and cylinder', 'about 3 min (estimated)',
                  ('outline_coverage.md', 'outline_coverage.png')),
        Benchmark('validation/hybrid_colour.py', 'The hybrid\'s halves on one coat: its '
                  'strands against its fake fur, mean chromaticity and luminance, single and '
                  'multiple scattering, sphere, Dachshund and cow; the sphere and the cow at '
                  'D A_h 1, 4 and 10', '16 min (measured, beside the test suite)',
                  ('hybrid_colour.md',)),
        Benchmark('validation/multiple_patch.py', 'The multiple-scattering term against '
                  'strands on a flat patch: per-channel ratios for six coats, three '
                  'densities, two hair directions, sky and directional lights',
                  '7 min (measured)', ('multiple_patch.md',)),
        Benchmark('validation/curved_skin.py', 'Flat and curved skin against strands: '
                  'interior luminance, alpha(E) and the light side ray by ray',
                  'about 10 min (estimated)', ('curved_skin.md',)),
        Benchmark('validation/matrix.py', 'The validation matrix: fake fur against strands '
                  'on a flat patch from D A_h 0.1 to 15, three hair elevations, a sky and '
                  'three directional lights, five coats, a spread of hair directions; '
                  'single scattering (the shadow at depth and Goldman\'s) and all bounces',
                  '27 min (measured, beside other work)',
                  ('validation_matrix.md', 'validation_matrix.png')),
    ],
    'Investigations': [
        Benchmark('investigations/layer_cost.py', 'The layer\'s cost per sample against fake '
                  'fur alone, with the bare shell as the design\'s floor',
                  'about 15 min (estimated)', ('layer_cost.md',), timing='traced'),
        Benchmark('investigations/layer_breakdown.py', 'Figure 4 with the layer taken apart, '
                  'under path, volpath and prbvolpath (kernel times)',
                  'about 15 min (estimated)', ('layer_breakdown.md',), timing='traced'),
        Benchmark('investigations/layer_calls.py', 'The shell\'s BSDF calls against the '
                  'coat\'s on the same rays, and how far its walk takes them',
                  'about 5 min (estimated)', ('layer_calls.md',), timing='traced'),
        Benchmark('investigations/seam_profile.py', 'The hybrid\'s seam and the layer\'s rim '
                  'as mean luminance against strands', 'about 10 min (estimated)',
                  ('seam_profile.md',)),
    ],
}

DOC_HEAD = '''# Benchmarks

Generated by `docs/make_benchmarks.py` from the files under `benchmarks/results/` (do
not edit by hand: re-run a benchmark, then this script). Each section is one result file
as its benchmark wrote it, with the machine it ran on; what each benchmark asks and how
long it takes: [benchmarks/README.md](../benchmarks/README.md).
'''

INDEX_HEAD = '''# Benchmarks

Scripts that measure; tests never time anything. Each runs from a checkout as
`.venv/bin/python benchmarks/NAME.py` (`--help` for its options), prints ratios against
a baseline measured in the same run (configurations in fresh processes, alternating,
medians where it times), and writes its table under `results/`, through
`common.write_report` (whole or not at all). `common.py` holds the shared set-up (the
variant, the machine line, the sphere scene, the timing loops); `cases.py` the shared
cases (the sphere and the Dachshund, their strands, each method's scene, the masks and
error functions). `docs/benchmarks.md` gathers the results
(`.venv/bin/python docs/make_benchmarks.py`). Run times are a full run on the
development machine (2-core Intel Xeon, no GPU, `llvm_ad_rgb`); "estimated" ones were
not timed whole.
'''


def outputs_of(group):
    return [name for b in BENCHMARKS[group] for name in b.outputs]


def demoted(text, name):
    """A result file's Markdown with its headings one level down and its links to files
    beside it made relative to docs/."""
    text = re.sub(r'^(#+) ', lambda m: '#' + m.group(1) + ' ', text, flags=re.M)
    return re.sub(r'\]\((?!http|#|/|\.\./)([^)]+)\)', r'](../benchmarks/results/\1)', text)


def doc_page():
    out = [DOC_HEAD]
    for group, what in GROUPS.items():
        out += [f'## {group}', '', f'*{what[0].upper() + what[1:]}.*', '']
        for b in BENCHMARKS[group]:
            for name in b.outputs:
                path = os.path.join(RESULTS, name)
                if name.endswith('.md'):
                    out += [demoted(open(path).read().strip(), name), '']
                elif name.endswith('.png'):
                    out += [f'![{name}](../benchmarks/results/{name})', '']
    return '\n'.join(out).rstrip() + '\n'


def index_page():
    out = [INDEX_HEAD, 'The "times" column says what a benchmark\'s times are of: '
           + '; '.join(f'*{k}*: {v}' for k, v in TIMING.items()) + '; *-*: it times '
           'nothing.', '']
    for group, what in GROUPS.items():
        folder = {'Headline': 'benchmarks/', 'Validation': 'benchmarks/validation/',
                  'Investigations': 'benchmarks/investigations/'}[group]
        out += [f'## {group} (`{folder}`)', '', f'{what[0].upper() + what[1:]}.', '',
                '| script | question | run time | times | writes (results/) |',
                '|---|---|---|---|---|']
        for b in BENCHMARKS[group]:
            outs = ', '.join(f'[{n}](results/{n})' for n in b.outputs)
            out.append(f'| `{b.script}` | {b.question} | {b.runtime} | {b.timing or "-"} | '
                       f'{outs} |')
        out.append('')
    return '\n'.join(out).rstrip() + '\n'


def pages():
    return {DOC: doc_page(), INDEX: index_page()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='exit 1 if a page is stale')
    args = ap.parse_args(argv)
    status = 0
    for path, text in pages().items():
        rel = os.path.relpath(path, ROOT)
        if args.check:
            same = os.path.isfile(path) and open(path).read() == text
            print(f'{rel} is ' + ('up to date' if same else 'stale: run docs/make_benchmarks.py'))
            status |= 0 if same else 1
            continue
        sys.path.insert(0, ROOT)
        from fakefur_mi.images import atomic_outputs
        with atomic_outputs([path]) as (tmp,):
            with open(tmp, 'w') as fh:
                fh.write(text)
        print(f'wrote {rel}')
    return status


if __name__ == '__main__':
    sys.exit(main())
