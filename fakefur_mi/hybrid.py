"""Strands only where a scene needs them: a coat split between strands and fake fur.

Goldman's fake fur stands in for hairs much smaller than a pixel. Where a camera
resolves single hairs or sees the coat in silhouette, the coat must be strands: the
``fakefur_hybrid`` texture (fakefur_mi/plugins/fakefur_hybrid.py) says how much, w, at
each skin point. :func:`hybrid_scene` (a scene dict) and :func:`hybrid_strands` (a
loaded scene, the coat's ``hybrid`` option in the loaders) grow strands with that
weight (each root of a full-density coat kept with probability w, so the strands have
density w D) and give the skin's fakefur coat the density (1 - w) D through the
texture: the two opacities combine to the full coat's, exp(-w x) exp(-(1 - w) x) =
exp(-x), and there is no seam to hide.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Any, Callable, Mapping, Optional, Sequence
from types import ModuleType

import drjit as dr
import numpy as np

import mitsuba as mi

from .params import FakeFurError, is_coat, shape_name
from .plugins.fakefur_hybrid import Camera, hybrid_texture, strand_weight
from .strands import Strands

MARGIN_LENGTHS = 2.0  # the coat within this many hair lengths of the frame counts as seen


def jit_variant(mi: ModuleType) -> str:
    """The active variant where it is a JIT one; for a scalar variant the llvm_ad_ (or
    cuda_ad_) variant of the same colour, which growing strands needs."""
    import drjit as dr
    variant = mi.variant()
    if not variant.startswith('scalar_'):
        return variant
    colour = variant.split('_', 1)[1]
    for backend, prefix in ((dr.JitBackend.LLVM, 'llvm_ad_'), (dr.JitBackend.CUDA, 'cuda_ad_')):
        if prefix + colour in mi.variants() and dr.has_backend(backend):
            return prefix + colour
    raise ValueError(f'hybrid: growing the hybrid\'s strands needs a JIT variant beside '
                     f'{variant} (llvm_ad_{colour} or cuda_ad_{colour}), and this Mitsuba '
                     'has none that runs here')


def strand_normalization(multiple_scattering: bool) -> str:
    """The hybrid's strand hair: the energy-conserving ``fibre`` hair where the coat
    adds multiple scattering (that is the light its term returns, bounced between
    fibres), Goldman's ``goldman`` hair where it does not (single scattering)."""
    return 'fibre' if multiple_scattering else 'goldman'


def kept_roots(cam: Camera, full: Strands, density: float, radius: float, seed: int,
               **kw: float) -> Strands:
    """The roots of ``full`` (Strands of the whole coat) the strands keep: each with
    probability w, its strand weight for ``cam`` (a JIT variant)."""
    from . import strands as S
    keep = np.zeros(len(full), bool)
    assert full.normals is not None  # strands.grow gives them
    if len(full):
        w = np.array(strand_weight(cam, mi.Point3f(full.roots.T), mi.Vector3f(full.normals.T),
                                   density, radius, **kw))
        keep = np.random.default_rng(seed + 1).random(len(full)) < np.broadcast_to(
            w, (len(full),))
    return S.Strands(full.roots[keep], full.tangents[keep], full.length, full.radius_base,
                     full.radius_tip, full.seconds, full.normals[keep])


def split_options(length: float) -> dict[str, float]:
    """The strand_weight options of the hybrid: Goldman's criteria at one hair per
    pixel, the outline below |N.V| = 0.2, the coat seen within MARGIN_LENGTHS hair
    lengths of the frame."""
    return dict(hairs_per_pixel=1.0, hair_pixels=1.0, silhouette=0.2,
                margin=MARGIN_LENGTHS * length)


def hybrid_scene(fur_scene: Mapping[str, Any], shape_key: str, workdir: str, seed: int = 0,
                 hairs_per_pixel: float = 1.0, hair_pixels: float = 1.0,
                 silhouette: float = 0.2, normalization: Optional[str] = None,
                 tangent: Optional[Sequence[float]] = None) -> tuple[dict[str, Any], Strands]:
    """(scene dict, Strands): ``fur_scene``'s fakefur coat on ``shape_key`` split for
    its camera: strands (written to ``workdir``) where w > 0, fakefur of density
    (1 - w) D on the skin. The coat needs ``length``, ``radius_base``, ``radius_tip``
    and a constant ``density``; ``tangent`` as for strands.grow; ``normalization``
    of the strands' hair by default :func:`strand_normalization`. In a scalar variant
    the strands are grown in its JIT twin (:func:`jit_variant`). The coat's ``hybrid``
    option does the same in the loaders (:func:`hybrid_strands`)."""
    import mitsuba as mi
    from . import strands as S
    from .params import DEFAULT_MULTIPLE_SCATTERING
    scene = dict(fur_scene)
    shape = dict(scene[shape_key])
    fur = dict(shape['bsdf'])
    if fur.get('shell'):
        # the layer's BSDF follows a ray to the skin through a scene of the skin alone:
        # strands inside the layer would be passed over
        raise ValueError('hybrid: the hybrid does not combine with the fur layer ("shell"): '
                         'its silhouette strands stand in for the layer')
    if normalization is None:
        normalization = strand_normalization(fur.get('multiple_scattering',
                                                     DEFAULT_MULTIPLE_SCATTERING))
    density = float(fur['density'])
    length, rb, rt = (float(fur[k]) for k in ('length', 'radius_base', 'radius_tip'))
    cam = Camera.from_dict(scene['sensor'])
    kw = dict(split_options(length), hairs_per_pixel=hairs_per_pixel,
              hair_pixels=hair_pixels, silhouette=silhouette)
    radius = 0.5 * (rb + rt)
    skin = dict(shape)
    skin.pop('bsdf')
    # growing and weighing the roots takes arrays of points: in a scalar variant, in the
    # JIT variant of the same colour (the strands and the weights are numpy arrays)
    with mi.scoped_set_variant(jit_variant(mi)):
        full = S.grow(mi.load_dict(skin), density, length, rb, rt, seed=seed,
                      spread=float(fur.get('spread', 0.0)),
                      tangent=tangent)
        kept = kept_roots(cam, full, density, radius, seed, **kw)
    os.makedirs(workdir, exist_ok=True)
    curve = os.path.join(workdir, f'{shape_key}_hybrid_strands.txt')
    tangents = os.path.join(workdir, f'{shape_key}_hybrid_tangents.npy')
    fur['density'] = hybrid_texture(cam, density, radius, **kw)
    shape['bsdf'] = fur
    scene[shape_key] = shape
    if len(kept):
        S.write(kept, curve, tangents)
        scene[shape_key + '_strands'] = S.strands_shape(fur, curve, tangents, normalization)
    return scene, kept


# -- the coat's ``hybrid`` option, in the loaders ------------------------------------

STRAND_PARAMS = ('hair_color', 'specular_color', 'kd', 'ks', 'exponent', 'reflect',
                 'transmit')  # what the strands' hair takes of the coat


def _constant(coat: mi.BSDF, shape: mi.Shape, name: str) -> float:
    """The value of the coat's parameter ``name``, which the hybrid needs constant."""
    tex = coat.texture(name)
    if tex.is_spatially_varying():
        raise FakeFurError(f'fakefur: the hybrid on {shape_name(shape)} needs a constant '
                           f'"{name}" (it grows strands of one {name}); this coat gives a '
                           f'texture')
    return float(dr.slice(tex.mean()))


def _plan(scene: mi.Scene, seed: int) -> list[tuple[int, Strands, dict[str, Any]]]:
    """[(index in scene.shapes(), kept Strands, fakefur_hybrid dict)] for the coats with
    ``hybrid``, split for the scene's first sensor (a JIT variant)."""
    from . import strands as S
    plans = []
    for i, shape in enumerate(scene.shapes()):
        coat = shape.bsdf()
        if not (is_coat(coat) and coat.wants_hybrid):
            continue
        if not scene.sensors():
            raise FakeFurError(f'fakefur: the hybrid on {shape_name(shape)} splits the '
                               'coat for the scene\'s camera, and this scene has none')
        try:
            cam = Camera.from_sensor(scene.sensors()[0])
        except ValueError as e:
            raise FakeFurError(f'fakefur: {e}') from None
        for name in STRAND_PARAMS:
            _constant(coat, shape, name)
        density, length, rb, rt = (_constant(coat, shape, n) for n in
                                   ('density', 'length', 'radius_base', 'radius_tip'))
        radius = 0.5 * (rb + rt)
        kw = split_options(length)
        # the coat's spread of hair directions: the strands grown with it
        spread = _constant(coat, shape, 'spread') if coat.has_texture('spread') else 0.0
        full = S.grow(shape, density, length, rb, rt, seed=seed,
                      direction=coat.hair_direction, spread=spread)
        plans.append((i, kept_roots(cam, full, density, radius, seed, **kw),
                      hybrid_texture(cam, density, radius, **kw)))
    return plans


def hybrid_strands(scene: mi.Scene, source: Optional[Callable[[], mi.Scene]] = None,
                   seed: int = 0, workdir: Optional[str] = None) -> list[tuple[str, mi.Shape]]:
    """The strands of the coats in ``scene`` that ask for ``hybrid``, as (name, shape)
    pairs to add to it; each such coat gets its share of the density
    (split_density). In a scalar variant the split is planned on ``source()``, the
    same scene loaded in the variant's JIT twin (:func:`jit_variant`): growing strands
    takes arrays of points. The strands' files (``NAME.txt``, ``NAME_tangents.npy``)
    are written to ``workdir`` and kept there (``fakefur layer`` writes them out), or
    to a temporary folder: a shape reads them as it loads."""
    from . import strands as S
    if not any(is_coat(s.bsdf()) and s.bsdf().wants_hybrid for s in scene.shapes()):
        return []
    if mi.Float is float:
        if source is None:
            raise FakeFurError('fakefur: the hybrid in a scalar variant is split in its '
                               'JIT twin, from the scene\'s file or dict: load it with '
                               'fakefur_mi.load_file or load_dict')
        with mi.scoped_set_variant(jit_variant(mi)):
            plans = _plan(source(), seed)
    else:
        plans = _plan(scene, seed)
    shapes, out = scene.shapes(), []
    with contextlib.ExitStack() as stack:
        folder = workdir or stack.enter_context(
            tempfile.TemporaryDirectory(prefix='fakefur_hybrid_'))
        for i, kept, share in plans:
            shape = shapes[i]
            coat = shape.bsdf()
            coat.split_density(mi.load_dict(share))
            if not len(kept):
                continue
            name = (shape.id() or f'shape_{i}') + '_strands'
            curve = os.path.join(folder, f'{name}.txt')
            tangents = os.path.join(folder, f'{name}_tangents.npy')
            S.write(kept, curve, tangents)
            # the curve file and the directions are read as the shape loads
            hair = {p: coat.texture(p) for p in STRAND_PARAMS}
            out.append((name, mi.load_dict({
                'type': 'linearcurve', 'filename': curve,
                'bsdf': dict(hair, type='fakefur_strand', tangents=tangents,
                             normalization=strand_normalization(
                                 coat.multiple_scattering))})))
    return out
