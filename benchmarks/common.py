"""Set-up shared by the benchmarks: the variant, the machine line, the sphere scene.

Each benchmark is a script (``python benchmarks/NAME.py``) that imports this
module from its own folder; every figure it prints is a ratio or a median from
one run on one machine, and ``machine()`` names that machine.
"""

import contextlib
import math
import os
import platform
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RESULTS = os.path.join(HERE, 'results')
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)  # run from a checkout without installing

# Table 1's lights as the scenes map them (docs/case-study.md, "Lights"): a directional key of
# irradiance 0.3 pi from the viewer's upper right, and ambient radiance 0.3.
CASE_STUDY_LIGHTS = {
    'key': {'type': 'directional', 'direction': [1.0, -1.0, -1.0],
            'irradiance': 0.3 * math.pi},
    'ambient': {'type': 'constant', 'radiance': 0.3},
}


def set_up(variant='llvm_ad_rgb'):
    """Set the variant and register fakefur; returns the mitsuba module."""
    import mitsuba as mi
    mi.set_variant(variant)
    import fakefur_mi  # noqa: F401  (registers fakefur)
    return mi


@contextlib.contextmanager
def scratch(name):
    """A folder under benchmarks/results for a run's strand files, removed after."""
    path = os.path.join(RESULTS, name)
    os.makedirs(path, exist_ok=True)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def save_report(path, lines):
    """Write the report ``lines`` to ``path``, whole or not at all
    (fakefur_mi.images.atomic_outputs, as the fakefur command writes)."""
    from fakefur_mi.images import atomic_outputs
    with atomic_outputs([path]) as (tmp,):
        with open(tmp, 'w') as fh:
            fh.write('\n'.join(lines) + '\n')


def write_report(name, lines):
    """save_report to benchmarks/results/``name``, then print the report."""
    save_report(os.path.join(RESULTS, name), lines)
    print('\n'.join(lines))


def render_times(mi, scene, counts, repeats=3):
    """{spp: seconds} for ``scene``: at each sample count of ``counts``, a warm-up render
    (the kernels compiled), then the median of ``repeats`` renders, each between
    ``dr.sync_thread()`` calls (the LLVM backend runs kernels asynchronously). Meant for
    a fresh process that holds this scene alone: Dr.Jit traces every plugin alive in a
    process into each render's call on BSDFs."""
    import statistics
    import time
    import drjit as dr
    out = {}
    for spp in counts:
        dr.eval(mi.render(scene, spp=spp, seed=0))
        times = []
        for k in range(repeats):
            dr.sync_thread()
            t0 = time.perf_counter()
            dr.eval(mi.render(scene, spp=spp, seed=1 + k))
            dr.sync_thread()
            times.append(time.perf_counter() - t0)
        out[spp] = statistics.median(times)
    return out


def fresh_process_times(jobs, command, rounds):
    """{job: {spp: seconds}}: ``rounds`` rounds in which each of ``jobs`` in turn runs
    ``command(job)`` (an argument list) in a fresh process, whose last line of output
    is {spp: seconds} as JSON (render_times there); the medians over the rounds."""
    import json
    import statistics
    import subprocess
    got = {job: {} for job in jobs}
    for _ in range(rounds):
        for job in jobs:
            out = subprocess.run(command(job), check=True, capture_output=True,
                                 text=True).stdout
            for n, t in json.loads(out.strip().splitlines()[-1]).items():
                got[job].setdefault(int(n), []).append(t)
    return {job: {n: statistics.median(v) for n, v in t.items()} for job, t in got.items()}


def machine():
    """One line naming the machine and the variant that the figures come from."""
    import drjit as dr
    import mitsuba as mi
    llvm = '.'.join(str(v) for v in dr.detail.llvm_version())
    return (f'{platform.machine()} {platform.processor() or ""}'.strip() +
            f', {os.cpu_count()} cores, {platform.system()}; Mitsuba {mi.__version__}, '
            f'Dr.Jit LLVM {llvm}; variant {mi.variant()}')


def sphere_scene(bsdf, res, spp=16, origin=(0.0, 0.0, 4.5), up=(0.0, 1.0, 0.0),
                 lights=None, max_depth=8, fov=30.0):
    """A unit sphere with ``bsdf`` seen from ``origin`` (a dict scene).

    Mitsuba's sphere has its poles (where its frame degenerates, dp/du = 0) at
    +-z: benchmarks that use the local tangent look from -y, up +z.
    """
    import mitsuba as mi
    w, h = (res, res) if isinstance(res, int) else res
    scene = {
        'type': 'scene',
        'integrator': {'type': 'path', 'max_depth': max_depth},
        'sensor': {'type': 'perspective', 'fov': fov,
                   'to_world': mi.ScalarTransform4f().look_at(
                       origin=list(origin), target=[0, 0, 0], up=list(up)),
                   'film': {'type': 'hdrfilm', 'width': w, 'height': h},
                   'sampler': {'type': 'independent', 'sample_count': spp}},
        'ball': {'type': 'sphere', 'bsdf': bsdf},
    }
    scene.update(CASE_STUDY_LIGHTS if lights is None else lights)
    return scene
