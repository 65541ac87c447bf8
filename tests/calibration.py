"""Calibration of the fit's report: many small fits of random coats, and whether the
truth lies inside the intervals the report gives (tests/test_fit.py,
benchmarks/fit_calibration.py).

Two scenes the fit was not tuned on, each with ``<default>``s for the fitted
parameters, the light and the resolution:

- ``ball``: a furred sphere under one key light and a blue ambient (the issue's
  first scene);
- ``cow``: the third-party cow of tests/data (5,804 triangles, no UVs), combed, under
  a key light and a sky.

True coats are drawn from the fitted parameters' ranges (params.py: the colours
and ks in [0, 1], kept off their ends; the exponent, a log parameter, log-uniform).
Every fit starts where a user would: grey hair, ks 0.5 and exponent 20 (the
defaults).
"""

import os
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COW = os.path.join(ROOT, 'tests', 'data', 'cow.obj')
PARAMS = ('hair_color', 'ks', 'exponent')
START = {'hair_color': (0.4, 0.4, 0.4), 'ks': 0.5, 'exponent': 20.0}
# the ranges truths are drawn from: inside params.py's, off their ends (a colour of 0
# or ks of 1 sits on the fit's clamp, where no interval is symmetric)
COLOR_RANGE = (0.05, 0.9)
KS_RANGE = (0.1, 0.9)
EXPONENT_RANGE = (5.0, 200.0)

_HEAD = '''<?xml version="1.0" encoding="utf-8"?>
<scene version="3.0.0">
    <default name="hair_color" value="0.4, 0.4, 0.4"/>
    <default name="ks" value="0.5"/>
    <default name="exponent" value="20"/>
    <default name="light" value="{light}"/>
    <default name="width" value="{width}"/>
    <default name="height" value="{height}"/>
    <integrator type="path"><integer name="max_depth" value="{depth}"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="{fov}"/>
        <transform name="to_world">
            <lookat origin="{origin}" target="{target}" up="0, {up}"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
        </film>
    </sensor>
'''

SCENES = {
    'ball': _HEAD.format(light='1, 0.8, -0.7', width=64, height=64, depth=3, fov=30,
                         origin='0, -4.5, 0.5', target='0, 0, 0', up='0, 1') + '''
    <shape type="sphere">
        <bsdf type="fakefur">
            <rgb name="hair_color" value="$hair_color"/>
            <rgb name="skin_color" value="0.75, 0.55, 0.5"/>
            <float name="density" value="6"/>
            <float name="ks" value="$ks"/>
            <float name="exponent" value="$exponent"/>
            <vector name="tangent" value="0.2, 1, 0.9"/>
        </bsdf>
    </shape>
    <emitter type="directional">
        <vector name="direction" value="$light"/>
        <rgb name="irradiance" value="3.5"/>
    </emitter>
    <emitter type="constant"><rgb name="radiance" value="0.05, 0.08, 0.2"/></emitter>
</scene>
''',
    'cow': _HEAD.format(light='-1, -1, -0.5', width=96, height=72, depth=4, fov=35,
                        origin='3.2, 0.6, 0.9', target='0, -0.05, 0', up='1, 0') + f'''
    <shape type="obj">
        <string name="filename" value="{COW}"/>
        <bsdf type="fakefur">
            <rgb name="hair_color" value="$hair_color"/>
            <rgb name="skin_color" value="0.9, 0.6, 0.55"/>
            <float name="density" value="20"/>
            <float name="ks" value="$ks"/>
            <float name="exponent" value="$exponent"/>
            <string name="tangent_space" value="comb"/>
            <vector name="tangent" value="0, 0, -1"/>
        </bsdf>
    </shape>
    <emitter type="directional">
        <vector name="direction" value="$light"/>
        <rgb name="irradiance" value="2.5"/>
    </emitter>
    <emitter type="constant"><rgb name="radiance" value="0.25"/></emitter>
</scene>
''',
}


def scene_file(name, folder):
    """The scene ``name`` written to ``folder``; returns its path."""
    path = os.path.join(folder, f'calibration_{name}.xml')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(SCENES[name])
    return path


def draw_truth(rng):
    """A random coat from the ranges above."""
    lo, hi = np.log(EXPONENT_RANGE[0]), np.log(EXPONENT_RANGE[1])
    return {'hair_color': tuple(float(x) for x in rng.uniform(*COLOR_RANGE, 3)),
            'ks': float(rng.uniform(*KS_RANGE)),
            'exponent': float(np.exp(rng.uniform(lo, hi)))}


def defines_of(values, extra=None):
    out = {k: (', '.join(f'{x:.6g}' for x in v) if np.size(v) > 1 else
               f'{float(np.ravel(v)[0]):.6g}') for k, v in values.items()}
    out.update(extra or {})
    return out


def render(mi, path, values, spp, seed, extra=None):
    from fakefur_mi.scene import load_scene
    return np.array(mi.render(load_scene(path, defines_of(values, extra)), spp=spp,
                              seed=seed))[..., :3]


def relative_l2(img, target):
    from fakefur_mi.fit.problem import REL_EPS
    return float(np.mean((img - target) ** 2 / (target ** 2 + REL_EPS)))


def calibrate_one(mi, path, truth, seed, iters=80, spp=16, target_spp=256, check_spp=0,
                  extra=None, global_search=True):
    """Fit one random coat: a target rendered at ``target_spp`` from ``truth``, a fit
    from START with the report. Returns a record: per label (hair_color[r], ...,
    ks, exponent) the truth, the fitted value, the reported interval (None where
    "not determined") and whether it covers the truth; the fit's and the report's
    seconds; with ``check_spp``, the converged loss against the target of the fitted
    and of the true coat, and the target's own noise (its loss against a second target
    rendered with another seed)."""
    from fakefur_mi.fit import FitOptions, fit
    target = render(mi, path, truth, target_spp, seed, extra)
    t0 = time.perf_counter()
    r = fit(path, target, list(PARAMS),
            FitOptions(iters=iters, spp=spp, seed=seed, progress=False, report=True,
                       global_search=global_search),
            defines=defines_of(START, extra))
    wall = time.perf_counter() - t0
    rep = r.after
    rows = {}
    for name, key in r.keys:
        got = np.asarray(r.values[key], np.float64).ravel()
        true = np.ravel(truth[name])
        for c, (g, t) in enumerate(zip(got, true)):
            label = f'{name}[{"rgb"[c]}]' if got.size == 3 else name
            iv = rep.interval(label, float(g))
            rows[label] = dict(truth=float(t), fitted=float(g), interval=iv,
                               covered=None if iv is None else bool(iv[0] <= t <= iv[1]),
                               why=rep.undetermined.get(label), moving=label in rep.moving)
    rec = dict(rows=rows, seconds=wall, fit_seconds=r.seconds, clipped=on_the_clip(truth),
               report_seconds=r.report_seconds, iterations=len(r.losses),
               extended=r.extended,
               converged=r.converged, truth=truth)
    if check_spp:
        fitted = {name: np.asarray(r.values[key]).ravel() for name, key in r.keys}
        second = render(mi, path, truth, target_spp, seed + 1, extra)
        rec['loss_fitted'] = relative_l2(render(mi, path, fitted, check_spp, seed + 2, extra),
                                         target)
        rec['loss_true'] = relative_l2(render(mi, path, truth, check_spp, seed + 2, extra),
                                       target)
        rec['target_noise'] = relative_l2(second, target) / 2
    return rec


def on_the_clip(truth, kd=0.5):
    """Whether the true coat's hair albedo kd C_h + ks (the scenes' kd, white highlight)
    reaches the model's clip in a channel (fakefur_mi.fit.report.ALBEDO_MARGIN), where the image barely
    depends on that channel's colour and the report gives no interval."""
    from fakefur_mi.fit.report import ALBEDO_MARGIN
    return bool(max(truth['hair_color']) * kd + truth['ks'] >= 1.0 - ALBEDO_MARGIN)


def coverage(records):
    """(pairs with an interval, of them covered, pairs "not determined")."""
    rows = [row for rec in records for row in rec['rows'].values()]
    determined = [row for row in rows if row['interval'] is not None]
    return len(determined), sum(row['covered'] for row in determined), \
        len(rows) - len(determined)


def temporary_scenes():
    """A temporary folder holding both scenes: (folder object, {name: path})."""
    folder = tempfile.TemporaryDirectory(prefix='fakefur_calibration_')
    return folder, {name: scene_file(name, folder.name) for name in SCENES}
