"""Scenes: the shipped ones, variants, loading, resolution and rendering.

The library side of the ``fakefur`` command (and of the fit, the benchmarks and
the docs): everything here raises :class:`SceneError` with one line naming the
problem, never prints an error, and never exits.

The case study's scenes ship inside the package (``fakefur_mi.scenes``, the
repository's ``scenes/`` folder) and are found with :mod:`importlib.resources`,
so they work from a wheel as from a checkout.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import os
import re
import sys
import time
from typing import Any, Mapping, Optional, TYPE_CHECKING, TextIO, Union
import xml.etree.ElementTree as ET

import numpy as np

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


class SceneError(ValueError):
    """A scene could not be found, loaded or prepared: one line naming why."""


# -- the shipped scenes ----------------------------------------------------------

def scenes_dir() -> str:
    """The folder of the shipped scenes (the package ``fakefur_mi.scenes``)."""
    return str(importlib.resources.files('fakefur_mi.scenes'))


def shipped_scene(name: str) -> str:
    """Path of a shipped scene file, e.g. ``shipped_scene('dachshund_fig4.xml')``."""
    path = os.path.join(scenes_dir(), name)
    if not os.path.isfile(path):
        raise SceneError(f'no shipped scene "{name}" (in {scenes_dir()})')
    return path


def default_scene() -> str:
    """The default scene of ``fakefur render``: the case study's Figure 4."""
    return shipped_scene('dachshund_fig4.xml')


# -- variants --------------------------------------------------------------------

def pick_variant(requested: Optional[str] = None) -> str:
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


def pick_ad_variant(requested: Optional[str] = None) -> str:
    """An AD RGB variant for fitting: the requested one, else cuda_ad_rgb or llvm_ad_rgb."""
    if requested is None:
        requested = 'cuda_ad_rgb' if pick_variant() == 'cuda_ad_rgb' else 'llvm_ad_rgb'
    return pick_variant(requested)


def set_variant(requested: Optional[str] = None) -> str:
    """Set (and return) the requested or fastest usable variant; fakefur is registered."""
    import mitsuba as mi
    variant = pick_variant(requested)
    mi.set_variant(variant)
    from .registry import register
    register()
    return variant


# -- loading ---------------------------------------------------------------------

def root_cause(exc: BaseException) -> BaseException:
    """The innermost exception behind ``exc``: Dr.Jit wraps errors raised inside a
    kernel (``... custom differentiable operation. (see above)``) around their cause."""
    seen = set()
    while id(exc) not in seen:
        seen.add(id(exc))
        inner = exc.__cause__ or exc.__context__
        if inner is None:
            break
        exc = inner
    return exc


# Where Mitsuba's parser puts an error, in its message's first line: groups 'path (line
# L, col C)', the path, the line
LOCATION = re.compile(r'(?:At|Error while loading|While loading) '
                      r'((.+?) \(line (\d+), col \d+\))')


def _element_filename(path: str, line: int) -> Optional[str]:
    """The ``filename`` of the XML element at ``line`` of ``path``, if it names one
    within its first lines."""
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()[line - 1:line + 4]
    except (OSError, UnicodeDecodeError):
        return None
    got = re.search(r'name="filename"\s+value="([^"]+)"', ' '.join(lines))
    return got.group(1) if got else None


def mitsuba_message(exc: BaseException) -> str:
    """One line from a Mitsuba loading or rendering error (it may hold a plugin's
    traceback, or wrap the error raised inside a kernel)."""
    if 'see above' in str(exc) or not str(exc).strip():
        exc = root_cause(exc)
    text = str(exc).strip()
    lines = text.splitlines()
    last = lines[-1] if text else type(exc).__name__
    first = lines[0] if text else ''
    where = LOCATION.search(first)
    items = [line.strip()[2:] for line in lines[1:] if line.strip().startswith('- ')]
    if items and first.rstrip().endswith(':'):
        # a message and its list ("Found 1 unreferenced property in ...:\n  - integer
        # "max_depth": 6"): the message (after its location), then the items
        head = (first[where.end():].lstrip(': ') if where else
                re.sub(r'^\[[\w.]+:\d+\] ', '', first)).rstrip(': ')
        last = f'{head}: ' + '; '.join(items)
    last = re.sub(r'^\w*Error: ', '', last)
    last = re.sub(r'^\[[\w.]+:\d+\] ', '', last)
    # an image a bitmap texture cannot read (truncated, corrupt, not an image): which
    # file, from the scene's element that Mitsuba points at, and that it is the image
    if 'plugin of type "bitmap"' in text:
        detail = re.sub(r'^.*?plugin of type "bitmap": ', '', last)
        detail = re.sub(r'\[[\w.]+(?::\d+)?\] |Bitmap: |Fatal libpng error: ', '', detail)
        detail = re.sub(r'\[[0-9A-F]{2}\]|[^ -~]', '', detail)[:100]  # the file's bytes
        image = _element_filename(where.group(2), int(where.group(3))) if where else None
        last = ((f'image "{image}"' if image else 'the bitmap texture\'s image')
                + f' cannot be read: a truncated or corrupt file, or not an image ({detail})')
    # an empty mesh file: Mitsuba cannot map zero bytes to memory
    unmapped = re.search(r'\[MemoryMappedFile\] Could not map "([^"]+)" to memory', last)
    if unmapped and os.path.isfile(unmapped.group(1)) and \
            os.path.getsize(unmapped.group(1)) == 0:
        last = f'mesh "{unmapped.group(1)}" is empty'
    unused = re.findall(r'\$(\w+)=', text)
    if 'unused parameters' in text and unused:
        return ('the scene declares no parameter ' + ', '.join(f'"{u}"' for u in unused)
                + ' (-D sets a <default> of the XML scene)')
    if where and where.group(1) not in last:
        return f'{where.group(1)}: {last}'
    return last


def typed_value(text: str) -> Union[str, bool, int, float, list[float]]:
    """A -D value as a Python scene script gets it, typed as Mitsuba's XML parser reads
    the same text: true / false -> bool, a whole number -> int, a number -> float,
    comma-separated numbers -> a list of floats, anything else the string itself."""
    t = text.strip()
    if t.lower() in ('true', 'false'):
        return t.lower() == 'true'
    if re.fullmatch(r'[+-]?\d+', t):
        return int(t)
    try:
        return float(t)
    except ValueError:
        pass
    parts = [p.strip() for p in t.split(',')]
    if len(parts) > 1:
        try:
            return [float(p) for p in parts]
        except ValueError:
            pass
    return text


def run_scene_script(path: str, defines: Mapping[str, str]) -> dict[str, Any]:
    """The dict scene that the script's ``make_scene(**defines)`` returns (the -D
    strings typed by :func:`typed_value`)."""
    typed = {k: typed_value(v) if isinstance(v, str) else v for k, v in defines.items()}
    spec = importlib.util.spec_from_file_location('fakefur_scene_script', path)
    assert spec is not None and spec.loader is not None  # a path to a .py file
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not hasattr(module, 'make_scene'):
        raise SceneError(f'scene script "{path}" defines no make_scene(**params)')
    try:
        return module.make_scene(**typed)
    except TypeError as e:
        raise SceneError(f'scene script "{path}": {e}') from None


def scene_tree(path: str, defines: Mapping[str, str],
               made_by: str) -> tuple[ET.Element, str, dict[str, str]]:
    """(tree, head, defines) of a scene file as an XML tree with its comments: an XML
    scene as it is, with its own head and ``defines`` to load it with; a Python scene
    script run with ``defines`` into a tree (nothing left to define), its head saying
    that ``made_by`` (e.g. "saved by fakefur view") made it from the script. Raises
    SceneError in one line."""
    from . import xmlscene
    if path.endswith('.py'):
        try:
            tree = xmlscene.dict_to_tree(run_scene_script(path, defines))
        except xmlscene.XMLSceneError as e:
            raise SceneError(f'"{path}": {e}') from None
        head = (f'<?xml version="1.0" encoding="utf-8"?>\n<!-- {made_by} from the scene '
                f'script {os.path.basename(path)} -->\n')
        return tree, head, {}
    try:
        root = xmlscene.parse(path).getroot()
    except xmlscene.XMLSceneError as e:
        raise SceneError(str(e)) from None
    return root, xmlscene.head_of(path, root.tag), dict(defines)


def load_scene(path: str, defines: Optional[Mapping[str, str]] = None) -> mi.Scene:
    """Load an XML scene or a Python scene script, with ``defines`` (name -> str)."""
    defines = defines or {}
    if not os.path.isfile(path):
        raise SceneError(f'scene file "{path}" does not exist')
    from . import load
    from .params import FakeFurError
    try:
        if path.endswith('.py'):
            return load.load_dict(run_scene_script(path, defines))
        return load.load_file(path, **defines)
    except SceneError:
        raise
    except FakeFurError as e:  # the preparation's (fakefur_mi.load.prepare)
        raise SceneError(f'"{path}": {str(e).removeprefix("fakefur: ")}') from None
    except Exception as e:  # Mitsuba's parser and plugin errors
        raise SceneError(f'cannot load "{path}": {mitsuba_message(e)}') from None


def set_resolution(scene: mi.Scene, res: tuple[int, int]) -> None:
    """Resize the scene's (first) film to ``res`` = (width, height), uncropped."""
    import mitsuba as mi
    params = mi.traverse(scene.sensors()[0])
    params['film.size'] = mi.ScalarVector2u(res)
    params['film.crop_size'] = mi.ScalarVector2u(res)
    params['film.crop_offset'] = mi.ScalarPoint2u(0, 0)
    params.update()


# Memory a render takes per pixel of the film: Mitsuba's film and its output (about
# 64 bytes, measured on llvm_ad_rgb at 1024x1024 and 2048x2048, 1-16 spp) and
# render_passes' float64 accumulation (two RGB images) and float32 result (60 bytes).
BYTES_PER_PIXEL = 124


def available_memory() -> Optional[int]:
    """Bytes of memory available to a new allocation (MemAvailable), or None."""
    try:
        with open('/proc/meminfo') as f:
            for line in f:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf('SC_AVPHYS_PAGES') * os.sysconf('SC_PAGE_SIZE')
    except (ValueError, OSError, AttributeError):
        return None


def check_film_memory(width: int, height: int) -> None:
    """Refuse, before rendering, a film whose render would not fit in memory."""
    need = width * height * BYTES_PER_PIXEL
    free = available_memory()
    if free is not None and need > 0.9 * free:
        raise SceneError(f'a {width}x{height} film needs about {need / 2**30:.1f} GiB to '
                         f'render and {free / 2**30:.1f} GiB is free: render it smaller '
                         '(--res)')


def prepared_scene(path: str, defines: Optional[Mapping[str, str]] = None,
                   res: Optional[tuple[int, int]] = None,
                   spp: Optional[int] = None) -> tuple[mi.Scene, int]:
    """(scene at ``res`` if given, spp: ``spp``, else the scene's own); a film too big
    for the memory is refused here, before any rendering."""
    if res:
        check_film_memory(*res)
    scene = load_scene(path, defines)
    if not scene.sensors():
        raise SceneError(f'scene "{path}" has no sensor to render from')
    if res:
        set_resolution(scene, res)
    else:
        check_film_memory(*scene.sensors()[0].film().size())
    return scene, spp or scene.sensors()[0].sampler().sample_count()


# -- rendering -------------------------------------------------------------------

class Progress:
    """A progress bar over steps, with the time spent and an ETA (on stderr).

    ``Progress.open`` is True while a bar's line is unfinished, so that an error
    message can start on a line of its own.
    """

    open = False

    def __init__(self, total: int, label: str, stream: Optional[TextIO] = None,
                 width: int = 28) -> None:
        self.total, self.label, self.width = total, label, width
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.done = 0
        self.show()

    def step(self, n: int = 1) -> None:
        self.done += n
        self.show()

    def show(self) -> None:
        elapsed = time.perf_counter() - self.start
        frac = self.done / self.total if self.total else 1.0
        bar = '#' * int(round(frac * self.width))
        eta = elapsed / self.done * (self.total - self.done) if self.done else float('nan')
        eta_text = f'ETA {eta:5.1f} s' if self.done else 'ETA   ...'
        self.stream.write(f'\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} '
                          f'{elapsed:6.1f} s  {eta_text}')
        if self.done >= self.total:
            self.stream.write('\n')
        Progress.open = self.done < self.total
        self.stream.flush()


def render_passes(scene: mi.Scene, spp: int, seed: int, label: str = 'render',
                  passes: Optional[int] = None, progress: bool = True) -> np.ndarray:
    """Render spp samples per pixel in passes (a progress step each); the mean image
    as float32 numpy (H, W, C)."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    passes = passes or min(spp, 16)
    counts = [spp // passes + (1 if i < spp % passes else 0) for i in range(passes)]
    bar = Progress(passes, label) if progress else None
    acc: Optional[np.ndarray] = None
    for i, n in enumerate(counts):
        img = mi.render(scene, spp=n, seed=seed * 100003 + i)
        dr.eval(img)
        part = np.array(img, dtype=np.float64) * n
        acc = part if acc is None else acc + part
        if bar:
            bar.step()
    assert acc is not None  # one pass at least
    return (acc / spp).astype(np.float32)


def orbit_target(scene: mi.Scene) -> tuple[np.ndarray, np.ndarray]:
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


def orbit_transform(origin: np.ndarray, target: np.ndarray,
                    angle: float) -> mi.ScalarTransform4f:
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
