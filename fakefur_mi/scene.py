"""Scenes: the shipped ones, variants, loading, resolution and rendering.

The library side of the ``fakefur`` command (and of the fit, the benchmarks and
the docs): everything here raises :class:`SceneError` with one line naming the
problem, never prints an error, and never exits.

The case study's scenes ship inside the package (``fakefur_mi.scenes``, the
repository's ``scenes/`` folder) and are found with :mod:`importlib.resources`,
so they work from a wheel as from a checkout.
"""

import importlib.resources
import importlib.util
import os
import re
import sys
import time


class SceneError(ValueError):
    """A scene could not be found, loaded or prepared: one line naming why."""


# -- the shipped scenes ----------------------------------------------------------

def scenes_dir():
    """The folder of the shipped scenes (the package ``fakefur_mi.scenes``)."""
    return str(importlib.resources.files('fakefur_mi.scenes'))


def shipped_scene(name):
    """Path of a shipped scene file, e.g. ``shipped_scene('dachshund_fig4.xml')``."""
    path = os.path.join(scenes_dir(), name)
    if not os.path.isfile(path):
        raise SceneError(f'no shipped scene "{name}" (in {scenes_dir()})')
    return path


def default_scene():
    """The default scene of ``fakefur render``: the case study's Figure 4."""
    return shipped_scene('dachshund_fig4.xml')


# -- variants --------------------------------------------------------------------

def pick_variant(requested=None):
    """The requested variant (checked), or the fastest usable: cuda, llvm, scalar."""
    import drjit as dr
    import mitsuba as mi
    from .llvm import llvm_problem
    variants = list(mi.variants())
    if requested is not None:
        if requested not in variants:
            raise SceneError(f'unknown variant "{requested}"; this Mitsuba has: '
                             + ', '.join(variants))
        if requested.startswith('cuda_') and not dr.has_backend(dr.JitBackend.CUDA):
            raise SceneError(f'variant "{requested}" needs a CUDA GPU, and none was found')
        if requested.startswith('llvm_') and llvm_problem():
            raise SceneError(f'variant "{requested}": {llvm_problem()}')
        return requested
    if 'cuda_ad_rgb' in variants and dr.has_backend(dr.JitBackend.CUDA):
        return 'cuda_ad_rgb'
    if 'llvm_ad_rgb' in variants and llvm_problem() is None:
        return 'llvm_ad_rgb'
    return 'scalar_rgb'


def pick_ad_variant(requested=None):
    """An AD RGB variant for fitting: the requested one, else cuda_ad_rgb or llvm_ad_rgb."""
    if requested is None:
        requested = 'cuda_ad_rgb' if pick_variant() == 'cuda_ad_rgb' else 'llvm_ad_rgb'
    return pick_variant(requested)


def set_variant(requested=None):
    """Set (and return) the requested or fastest usable variant; fakefur is registered."""
    import mitsuba as mi
    variant = pick_variant(requested)
    mi.set_variant(variant)
    import fakefur_mi  # noqa: F401  (registers fakefur for it)
    return variant


# -- loading ---------------------------------------------------------------------

def mitsuba_message(exc):
    """One line from a Mitsuba loading error (it may hold a plugin's traceback)."""
    text = str(exc).strip()
    last = text.splitlines()[-1] if text else type(exc).__name__
    first = text.splitlines()[0] if text else ''
    where = re.search(r'(?:At|Error while loading) (.+?\(line \d+, col \d+\))', first)
    last = re.sub(r'^\w*Error: ', '', last)
    last = re.sub(r'^\[[\w.]+:\d+\] ', '', last)
    unused = re.findall(r'\$(\w+)=', text)
    if 'unused parameters' in text and unused:
        return ('the scene declares no parameter ' + ', '.join(f'"{u}"' for u in unused)
                + ' (-D sets a <default> of the XML scene)')
    if where and where.group(1) not in last:
        return f'{where.group(1)}: {last}'
    return last


def run_scene_script(path, defines):
    """The dict scene that the script's ``make_scene(**defines)`` returns."""
    spec = importlib.util.spec_from_file_location('fakefur_scene_script', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not hasattr(module, 'make_scene'):
        raise SceneError(f'scene script "{path}" defines no make_scene(**params)')
    try:
        return module.make_scene(**defines)
    except TypeError as e:
        raise SceneError(f'scene script "{path}": {e}') from None


def load_scene(path, defines=None):
    """Load an XML scene or a Python scene script, with ``defines`` (name -> str)."""
    import mitsuba as mi
    defines = defines or {}
    if not os.path.isfile(path):
        raise SceneError(f'scene file "{path}" does not exist')
    try:
        if path.endswith('.py'):
            return mi.load_dict(run_scene_script(path, defines))
        return mi.load_file(path, **defines)
    except SceneError:
        raise
    except Exception as e:  # Mitsuba's parser and plugin errors
        raise SceneError(f'cannot load "{path}": {mitsuba_message(e)}') from None


def set_resolution(scene, res):
    """Resize the scene's (first) film to ``res`` = (width, height), uncropped."""
    import mitsuba as mi
    params = mi.traverse(scene.sensors()[0])
    params['film.size'] = mi.ScalarVector2u(res)
    params['film.crop_size'] = mi.ScalarVector2u(res)
    params['film.crop_offset'] = mi.ScalarPoint2u(0, 0)
    params.update()


def prepared_scene(path, defines=None, res=None, spp=None):
    """(scene at ``res`` if given, spp: ``spp``, else the scene's own)."""
    scene = load_scene(path, defines)
    if res:
        set_resolution(scene, res)
    return scene, spp or scene.sensors()[0].sampler().sample_count()


# -- rendering -------------------------------------------------------------------

class Progress:
    """A progress bar over steps, with the time spent and an ETA (on stderr)."""

    def __init__(self, total, label, stream=None, width=28):
        self.total, self.label, self.width = total, label, width
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.done = 0
        self.show()

    def step(self, n=1):
        self.done += n
        self.show()

    def show(self):
        elapsed = time.perf_counter() - self.start
        frac = self.done / self.total if self.total else 1.0
        bar = '#' * int(round(frac * self.width))
        eta = elapsed / self.done * (self.total - self.done) if self.done else float('nan')
        eta_text = f'ETA {eta:5.1f} s' if self.done else 'ETA   ...'
        self.stream.write(f'\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} '
                          f'{elapsed:6.1f} s  {eta_text}')
        if self.done >= self.total:
            self.stream.write('\n')
        self.stream.flush()


def render_passes(scene, spp, seed, label='render', passes=None, progress=True):
    """Render spp samples per pixel in passes (a progress step each); the mean image
    as float32 numpy (H, W, C)."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    passes = passes or min(spp, 16)
    counts = [spp // passes + (1 if i < spp % passes else 0) for i in range(passes)]
    bar = Progress(passes, label) if progress else None
    acc = None
    for i, n in enumerate(counts):
        img = mi.render(scene, spp=n, seed=seed * 100003 + i)
        dr.eval(img)
        img = np.array(img, dtype=np.float64) * n
        acc = img if acc is None else acc + img
        if bar:
            bar.step()
    return (acc / spp).astype(np.float32)


def orbit_target(scene):
    """(camera origin, the point it orbits): where its view ray passes the objects'
    centre (the shapes but one called ``floor``)."""
    import mitsuba as mi
    import numpy as np
    sensor = scene.sensors()[0]
    m = np.array(mi.traverse(sensor)['to_world'].matrix, dtype=np.float64).reshape(4, 4)
    origin, forward = m[:3, 3], m[:3, 2] / np.linalg.norm(m[:3, 2])
    shapes = [s for s in scene.shapes() if s.id() != 'floor'] or scene.shapes()
    lo = np.min([np.array(s.bbox().min) for s in shapes], axis=0)
    hi = np.max([np.array(s.bbox().max) for s in shapes], axis=0)
    centre = 0.5 * (lo + hi)
    return origin, origin + forward * float(np.dot(centre - origin, forward))


def orbit_transform(origin, target, angle):
    """The camera's to_world turned by ``angle`` (radians) about the vertical through
    ``target``."""
    import math
    import mitsuba as mi
    import numpy as np
    arm = np.asarray(origin, float) - np.asarray(target, float)
    c, s = math.cos(angle), math.sin(angle)
    o = np.asarray(target, float) + np.array([c * arm[0] + s * arm[2], arm[1],
                                              -s * arm[0] + c * arm[2]])
    return mi.ScalarTransform4f().look_at(origin=[float(x) for x in o],
                                          target=[float(x) for x in target], up=[0, 1, 0])
