"""Does the fit's report tell the truth, and how long does a fit take?

Calibration: on two scenes the fit was not tuned on (tests/calibration.py: a furred
sphere under a key light and a blue ambient, and the third-party cow, combed, under
a key light and a sky), ``--fits`` random coats each: a target at 256 spp from the
true hair_color, ks and exponent (drawn from params.py's ranges), a fit of all three
from grey hair, ks 0.5, exponent 20 with the report, and whether the truth lies
inside the reported 3-sigma interval. Per parameter: the (parameter, fit) pairs
with an interval, how many cover the truth (the target: >= 95 %), and how many the
report says "not determined". The fitted coat's converged error against the target
(relative L2 at 256 spp) is set against the true coat's plus the target's own noise.

Timing (``--scan``, instead, written to fit_scan.md; after one discarded run that
fills Dr.Jit's kernel cache): the cow at 320x240, two views (two key lights), 150 iterations
at most at 8 spp with the report, as one user's fit, in a fresh process; against it,
in fresh processes alternating with it, the fit as it stood before (no global stage,
no stopping rule, no polish: 150 Adam iterations with this version's decorrelated gradients, no report). Seconds
and the ratio; the report's share of the fit's time (the target: <= 20 %); the
target for the whole fit: < 5 minutes on 2 cores.

    python benchmarks/fit_calibration.py [--fits 8]        # -> results/fit_calibration.md
    python benchmarks/fit_calibration.py --scan [--rounds 1]  # -> results/fit_scan.md
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'tests'))

import calibration as C  # noqa: E402
from common import machine, set_up, write_report  # noqa: E402

SCAN_RES = (320, 240)
SCAN_LIGHTS = ('-1, -1, -0.5', '0.6, -1, 0.8')
SCAN_TRUTH = {'hair_color': (0.5, 0.25, 0.1), 'ks': 0.3, 'exponent': 40.0}


def run_calibration(mi, fits, iters, spp, seed):
    folder, paths = C.temporary_scenes()
    out = {}
    with folder:
        for name, path in paths.items():
            rng = np.random.default_rng(seed)
            recs = []
            for k in range(fits):
                truth = C.draw_truth(rng)
                rec = C.calibrate_one(mi, path, truth, seed=1000 * k + 11, iters=iters,
                                      spp=spp, check_spp=256)
                recs.append(rec)
                worst = max((abs(r['fitted'] - r['truth']) for r in rec['rows'].values()))
                print(f'{name} {k}: {rec["seconds"]:.1f} s, {rec["iterations"]} iterations, '
                      f'covered {sum(bool(r["covered"]) for r in rec["rows"].values())} '
                      f'of {sum(r["interval"] is not None for r in rec["rows"].values())}, '
                      f'worst error {worst:.3g}', flush=True)
            out[name] = recs
    return out


def scan_job(mode):
    """One scan fit in this process; prints its times as JSON."""
    mi = set_up()
    from fakefur_mi import fit as F
    folder, paths = C.temporary_scenes()
    with folder:
        path = paths['cow']
        size = {'width': str(SCAN_RES[0]), 'height': str(SCAN_RES[1])}
        targets = [C.render(mi, path, SCAN_TRUTH, 128, 5 + v, dict(size, light=light))
                   for v, light in enumerate(SCAN_LIGHTS)]
        views = [{'light': light} for light in SCAN_LIGHTS]
        defines = C.defines_of(C.START, size)
        t0 = time.perf_counter()
        now = mode == 'now'  # 'before': the fit as it stood, 150 Adam iterations, no more
        r = F.fit(path, targets, list(C.PARAMS),
                  F.FitOptions(iters=150, spp=8, progress=False, report=now, global_search=now,
                               polish=now, plateau_stop=now),
                  defines=defines, views=views)
        wall = time.perf_counter() - t0
        got = {name: np.asarray(r.values[key]).ravel().tolist() for name, key in r.keys}
        lines = r.after.lines() if r.after else []
    print(json.dumps(dict(wall=wall, fit=r.seconds, report=r.report_seconds,
                          stage=r.stage.seconds if r.stage else 0.0,
                          iterations=len(r.losses), values=got, report_lines=lines,
                          parts={k: round(v, 1) for k, v in r.timings.items()})))


def run_scan(rounds):
    """Alternating fresh processes, after one discarded run that fills Dr.Jit's kernel
    cache for both (a first fit on a machine also compiles its kernels: minutes)."""
    runs = {'now': [], 'before': []}
    subprocess.run([sys.executable, __file__, '--scan-job', 'now'], check=True,
                   capture_output=True, text=True)
    for _ in range(rounds):
        for mode in ('now', 'before'):
            out = subprocess.run([sys.executable, __file__, '--scan-job', mode], check=True,
                                 capture_output=True, text=True).stdout
            runs[mode].append(json.loads(out.strip().splitlines()[-1]))
            print(mode, runs[mode][-1]['wall'], flush=True)
    return runs


def pct(a, b):
    return f'{100 * a / b:.0f} %' if b else '-'


REASONS = (('flat', 'the loss is flat along it'),
           ('rival minima', 'the global stage found other minima'),
           ('end of range', 'end of its range'),
           ('albedo clip', 'where the model clips it'))


def reason(why):
    """The kind of a "not determined" reason (REASONS), by its words."""
    return next((kind for kind, words in REASONS if words in why), 'other')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--fits', type=int, default=8, help='random coats per scene')
    ap.add_argument('--iters', type=int, default=80)
    ap.add_argument('--spp', type=int, default=16)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--scan', action='store_true', help='time the scan fit instead')
    ap.add_argument('--rounds', type=int, default=1)
    ap.add_argument('--scan-job', choices=('now', 'before'), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.scan_job:
        return scan_job(args.scan_job)
    if args.scan:
        mi = set_up()
        runs = run_scan(args.rounds)
        now = runs["now"]
        med = {m: statistics.median(r['wall'] for r in runs[m]) for m in runs}
        rep = statistics.median(r['report'] for r in now)
        fit_s = statistics.median(r['fit'] for r in now)
        stage = statistics.median(r['stage'] for r in now)
        lines = ['# The fit: a scan at 320x240 in minutes', '',
                 f'Machine: {machine()}. `python benchmarks/fit_calibration.py --scan --rounds '
                 f'{args.rounds}`.', '',
                 '## A scan fit: the cow at 320x240, two views, 150 iterations at most, 8 spp', '',
                  f'Truth hair_color {SCAN_TRUTH["hair_color"]}, ks {SCAN_TRUTH["ks"]}, '
                  f'exponent {SCAN_TRUTH["exponent"]:g}; targets at 128 spp; start grey 0.4, '
                  f'ks 0.5, exponent 20. Fresh processes, alternating, {args.rounds} '
                  'round(s); medians. Targets: the whole fit < 5 min, the report <= 20 % of '
                  'the fit.', '',
                  '| fit | wall s | iterations | of it: global stage s | report s | '
                  'report / fit | fitted values |', '|---|---|---|---|---|---|---|']
        for label, m in (('now (global stage, stopping rule, polish, report)', 'now'),
                         ('before (150 Adam iterations, no report)', 'before')):
            r = runs[m][0]
            vals = '; '.join(f'{k} ' + ', '.join(f'{x:.3g}' for x in v)
                             for k, v in r['values'].items())
            lines.append(f'| {label} | {med[m]:.0f} | {r["iterations"]} | '
                         f'{r["stage"]:.0f} | {r["report"]:.1f} | '
                         f'{pct(r["report"], r["fit"])} | {vals} |')
        lines += ['', f'Now / before: {med["now"] / med["before"]:.2f}x the time; the report '
                  f'is {pct(rep, fit_s)} of the fit ({rep:.1f} s of {fit_s:.0f} s; the global '
                  f'stage {stage:.0f} s of it). The report after the fit said:', '']
        lines += [f'    {x}' for x in now[0]['report_lines']]
        lines += ['', 'Where the time went (the first "now" run, seconds): '
                  + ', '.join(f'{k} {v}' for k, v in now[0]['parts'].items())
                  + '. Kernels come from Dr.Jit\'s cache, filled by a discarded run first.']
        write_report('fit_scan.md', lines)
        return 0

    mi = set_up()
    t0 = time.perf_counter()
    cal = run_calibration(mi, args.fits, args.iters, args.spp, args.seed)
    lines = ['# The fit: calibration of its report, and its time', '',
             f'Machine: {machine()}. `python benchmarks/fit_calibration.py --fits {args.fits}'
             f'` ({(time.perf_counter() - t0) / 60:.0f} min).', '',
             f'## Coverage of the reported 3-sigma intervals ({args.fits} random coats per '
             f'scene, {args.iters} iterations at most, {args.spp} spp)', '',
             'True hair_color (each channel in [0.05, 0.9]), ks in [0.1, 0.9] and exponent '
             '(log-uniform in [5, 200]); every fit starts from grey hair 0.4, ks 0.5, '
             'exponent 20. Target: >= 95 % of the pairs with an interval cover the truth.', '',
             '| scene | parameter | pairs with an interval | covering the truth | '
             '"not determined" | median 3 sigma | median abs. error |',
             '|---|---|---|---|---|---|---|']
    total = [0, 0, 0]
    for name, recs in cal.items():
        labels = list(recs[0]['rows'])
        for label in labels:
            rows = [rec['rows'][label] for rec in recs]
            det = [r for r in rows if r['interval'] is not None]
            cov = sum(r['covered'] for r in det)
            half = [(r['interval'][1] - r['interval'][0]) / 2 for r in det]
            err = [abs(r['fitted'] - r['truth']) for r in rows]
            rel = label == 'exponent'
            fmt = (lambda x: f'{100 * x:.1f} %') if rel else (lambda x: f'{x:.3f}')
            if rel:
                half = [h / r['fitted'] for h, r in zip(half, det)]
                err = [e / r['truth'] for e, r in zip(err, rows)]
            lines.append(f'| {name} | {label} | {len(det)} | {cov} ({pct(cov, len(det))}) | '
                         f'{len(rows) - len(det)} | '
                         f'{fmt(statistics.median(half)) if half else "-"} | '
                         f'{fmt(statistics.median(err))} |')
            total[0] += len(det)
            total[1] += cov
            total[2] += len(rows) - len(det)
    clipped = sum(rec['clipped'] for recs in cal.values() for rec in recs)
    lines += ['', f'All: {total[1]} of {total[0]} pairs with an interval cover the truth '
              f'({pct(total[1], total[0])}); {total[2]} pairs "not determined". '
              f'{clipped} of {sum(len(r) for r in cal.values())} true coats have a hair '
              'albedo kd C_h + ks at the model\'s clip in a channel, where the report gives '
              'no interval for that channel, ks, and what trades off with them.', '']
    rows = [row for recs in cal.values() for rec in recs for row in rec['rows'].values()]
    kinds = [reason(row['why']) for row in rows if row['why']]
    moving = [row for row in rows if row['moving']]
    ext = [rec['extended'] for recs in cal.values() for rec in recs]
    lines += ['Why "not determined" (a trade-off with such a parameter counted with it): '
              + (', '.join(f'{kind} {kinds.count(kind)}' for kind, _ in REASONS + (('other', ''),)
                           if kinds.count(kind)) or 'none') + '. '
              f'Fits that went on past {args.iters} iterations while still moving: '
              f'{sum(e > 0 for e in ext)} of {len(ext)} (up to {max(ext)} more); pairs whose '
              f'interval says the fit was still moving at the ceiling (widened by its last '
              f'step): {len(moving)}, {sum(bool(r["covered"]) for r in moving)} covering the '
              'truth.', '',
              '## The fitted coat against the true one', '',
              'Relative L2 against the target at 256 spp (the same seed for both coats), and '
              'the target\'s own noise (half its loss against a second target). Target: the '
              'fitted coat no worse than the true coat plus the target\'s noise.', '',
              '| scene | fits | fitted <= true + noise | median fitted / true | '
              'median iterations | median fit s | median report s | report share |',
              '|---|---|---|---|---|---|---|---|']
    for name, recs in cal.items():
        ok = sum(r['loss_fitted'] <= r['loss_true'] + r['target_noise'] for r in recs)
        ratio = statistics.median(r['loss_fitted'] / r['loss_true'] for r in recs)
        fit_s = statistics.median(r['fit_seconds'] for r in recs)
        rep_s = statistics.median(r['report_seconds'] for r in recs)
        lines.append(f'| {name} | {len(recs)} | {ok} | {ratio:.3f} | '
                     f'{statistics.median(r["iterations"] for r in recs):.0f} | {fit_s:.1f} | '
                     f'{rep_s:.1f} | {pct(rep_s, fit_s)} |')
    write_report('fit_calibration.md', lines)


if __name__ == '__main__':
    sys.exit(main())
