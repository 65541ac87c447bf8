"""Strands only where a scene needs them: a coat split between strands and fake fur.

Goldman's fake fur stands in for hairs much smaller than a pixel. For one camera,
:func:`strand_weight` says how much of the coat at a skin point must be explicit
strands: 1 where single hairs are resolved (fewer than ``hairs_per_pixel`` roots in
a pixel's footprint on the skin, or a hair wider than ``hair_pixels`` pixels) or
where the coat is in silhouette (|N.V| below ``silhouette``), 0 where neither holds,
with a smooth ramp between (a factor 4 in hairs per pixel and in width, a factor 2
in |N.V|); only where the camera sees (in its frustum, facing it or at the
outline). :func:`hybrid_scene` grows strands with that weight w (each root of a
full-density coat kept with probability w, so the strands have density w D) and
gives the skin's fakefur coat the density (1 - w) D through the ``fakefur_hybrid``
texture: the two opacities combine to the full coat's, exp(-w x) exp(-(1 - w) x) =
exp(-x), and there is no seam to hide.

A path from the skin crosses hairs rooted along its way, not only at its own
point: at the outline a camera ray runs over several hair heights of skin, from the
silhouette's strands into the ramp and the fake fur. So the coat does not take w at
its point but the mean of w over the roots under the path along its incoming
direction E, up through the layer (:meth:`FakeFurLOD.along_path`, with the skin's
curvature where the coat has it): the strands the path meets, sum w D, and the fake
fur's (1 - mean w) D add up to the full coat's along that path.
"""

import math
import os
import tempfile
from dataclasses import dataclass

import drjit as dr
import numpy as np

import mitsuba as mi

from .bsdfs import variant_class
from .bsdfs.fakefur import is_coat
from .model.curved import curved_path
from .model.split import with_density
from .params import FakeFurError, shape_name

RAMP = 4.0        # the resolved criteria fade over a factor 4
SIL_RAMP = 2.0    # the silhouette over a factor 2 in |N.V|
FRAME_MARGIN = 0.05
MARGIN_LENGTHS = 2.0  # the coat within this many hair lengths of the frame counts as seen


@dataclass
class Camera:
    """What the weight needs of a perspective camera (fov along x)."""
    origin: tuple
    forward: tuple
    right: tuple
    up: tuple
    tan_half_x: float
    tan_half_y: float
    width: int

    @classmethod
    def from_dict(cls, sensor):
        """From a perspective sensor's dict (:meth:`from_sensor` of it loaded)."""
        if sensor.get('type') != 'perspective':
            raise ValueError('hybrid: the camera must be a perspective sensor')
        return cls.from_sensor(mi.load_dict(sensor))

    @classmethod
    def from_sensor(cls, sensor):
        """From a loaded perspective sensor (its ``x_fov`` whatever its ``fov_axis``)."""
        import mitsuba as mi
        if sensor.class_name() != 'PerspectiveCamera':
            raise ValueError(f'the hybrid splits the coat for a perspective camera; the '
                             f'scene\'s first sensor is a {sensor.class_name()}')
        params = mi.traverse(sensor)
        m = np.array(params['to_world'].matrix, np.float64).reshape(4, 4)
        w, h = (int(c) for c in sensor.film().size())
        fov = params['x_fov']
        fov = float(fov[0] if hasattr(fov, '__getitem__') else fov)
        t = math.tan(math.radians(fov) / 2.0)
        unit = lambda v: tuple(float(c) for c in v / np.linalg.norm(v))  # noqa: E731
        return cls(origin=tuple(float(c) for c in m[:3, 3]), forward=unit(m[:3, 2]),
                   right=unit(-m[:3, 0]), up=unit(m[:3, 1]), tan_half_x=t,
                   tan_half_y=t * h / w, width=w)

    def pixel_size(self, distance):
        """The side of a pixel at ``distance`` along the view axis."""
        return 2.0 * distance * self.tan_half_x / self.width


def _ramp_down(x, lo, hi):
    """1 below lo, 0 above hi, linear in log x between."""
    return dr.clip((math.log(hi) - dr.log(dr.maximum(x, 1e-30))) / math.log(hi / lo),
                   0.0, 1.0)


def in_frame(cam, p, margin=0.0):
    """Whether points p (world) are in front of the camera and inside its frame, the
    frame grown by FRAME_MARGIN of it and by ``margin`` in world units;
    (mask, distance along the view axis)."""
    vec = type(p)
    rel = p - vec(*cam.origin)
    z = dr.dot(rel, vec(*cam.forward))
    ok = z > -margin
    zs = dr.maximum(z, 1e-6)
    x = dr.abs(dr.dot(rel, vec(*cam.right))) - margin
    y = dr.abs(dr.dot(rel, vec(*cam.up))) - margin
    lim = 1.0 + FRAME_MARGIN
    return ok & (x <= lim * zs * cam.tan_half_x) & (y <= lim * zs * cam.tan_half_y), zs


def strand_weight(cam, p, n, density, radius, hairs_per_pixel=1.0, hair_pixels=1.0,
                  silhouette=0.2, margin=0.0):
    """w in [0, 1]: the share of the coat at skin points p (normals n, Dr.Jit
    vectors, world space) that must be strands for ``cam``; ``density`` D and the
    hair's mean ``radius`` there. ``silhouette`` 0 grows none for the outline.
    ``margin``: the world distance around the frame where the coat counts as seen
    (hairs rooted there reach into a close-up and shadow it: MARGIN_LENGTHS hair
    lengths in hybrid_scene)."""
    vec = type(p)
    v = vec(*cam.origin) - p
    v = v / dr.maximum(dr.norm(v), 1e-30)
    cos = dr.dot(n, v)
    seen, zs = in_frame(cam, p, margin)
    pixel = 2.0 * zs * cam.tan_half_x / cam.width
    hpp = density * pixel * pixel / dr.maximum(dr.abs(cos), 1e-3)
    width_px = 2.0 * radius / pixel
    resolved = dr.maximum(_ramp_down(hpp, hairs_per_pixel, hairs_per_pixel * RAMP),
                          1.0 - _ramp_down(width_px, hair_pixels / RAMP, hair_pixels))
    resolved = dr.select(cos > 0.0, resolved, 0.0)
    if silhouette > 0.0:
        sil = _ramp_down(dr.abs(cos), silhouette, silhouette * SIL_RAMP)
    else:
        sil = 0.0
    return dr.select(seen, dr.maximum(resolved, sil), 0.0)


class FakeFurLODTexture:
    """The methods of the ``fakefur_hybrid`` texture: (1 - w) D, the fake fur's share of
    the density; a fakefur coat takes it along its incoming path (along_path)."""

    def __init__(self, props):
        mi.Texture.__init__(self, props)
        self.m_density = float(props.get('density'))
        self.m_radius = float(props.get('radius'))
        self.m_hpp = float(props.get('hairs_per_pixel', 1.0))
        self.m_px = float(props.get('hair_pixels', 1.0))
        self.m_sil = float(props.get('silhouette', 0.2))
        self.m_margin = float(props.get('margin', 0.0))
        self.m_cam = Camera(
            origin=tuple(props.get('origin')), forward=tuple(props.get('forward')),
            right=tuple(props.get('right')), up=tuple(props.get('up')),
            tan_half_x=float(props.get('tan_half_x')),
            tan_half_y=float(props.get('tan_half_y')), width=int(props.get('width')))

    @property
    def camera(self):
        """The Camera the coat is split for."""
        return self.m_cam

    @property
    def full_density(self):
        """D, the density of the whole coat (strands and fake fur)."""
        return self.m_density

    def weight(self, si, active=True):
        return strand_weight(self.m_cam, si.p, si.sh_frame.n, self.m_density,
                             self.m_radius, self.m_hpp, self.m_px, self.m_sil,
                             self.m_margin)

    def eval_1(self, si, active=True):
        return dr.select(active, self.m_density * (1.0 - self.weight(si, active)), 0.0)

    def along_path(self, si, p, v, active=True):
        """(1 - w) D along the direction v (local, v.z > 0) from si: w the mean strand
        weight over the roots under the straight path from the skin through the
        layer, each root weighed by the hairs the path meets there
        (model.curved.curved_path's nodes): at distance s along the path the skin's normal
        has turned to N + kappa s v. Over curved skin only (``p.curvature``, the
        coat's ``curved``): on flat skin the normal does not turn, and w at si is
        the mean. ``p``: the coat at si."""
        if p.curvature is None:
            return self.eval_1(si, active)
        full = with_density(p, self.m_density)  # the nodes' weights: all hairs
        kappa, nodes = curved_path(v, full)
        n, d = si.sh_frame.n, si.to_world(v)
        total = shared = 0.0
        for s, dx in nodes:
            root = dr.normalize(n + kappa * s * d)
            shared += dx * strand_weight(self.m_cam, si.p, root, self.m_density,
                                         self.m_radius, self.m_hpp, self.m_px,
                                         self.m_sil, self.m_margin)
            total += dx
        w = dr.select(total > 0.0, shared / dr.select(total > 0.0, total, 1.0),
                      self.weight(si, active))
        return dr.select(active, self.m_density * (1.0 - w), 0.0)

    def eval(self, si, active=True):
        return mi.Color3f(self.eval_1(si, active))

    def mean(self):
        return self.m_density

    def traverse(self, callback):
        pass

    def parameters_changed(self, keys=[]):
        pass

    def to_string(self):
        return (f'FakeFurLOD[density = {self.m_density}, hairs_per_pixel = {self.m_hpp}, '
                f'hair_pixels = {self.m_px}, silhouette = {self.m_sil}]')


def make_hybrid_texture_class(mi):
    """The ``fakefur_hybrid`` texture class for the active Mitsuba variant."""
    return variant_class(mi.Texture, FakeFurLODTexture, 'FakeFurLOD')


def hybrid_texture(cam, density, radius, hairs_per_pixel=1.0, hair_pixels=1.0,
                silhouette=0.2, margin=0.0):
    """The dict of a ``fakefur_hybrid`` texture for ``cam``."""
    return {'type': 'fakefur_hybrid', 'density': float(density), 'radius': float(radius),
            'hairs_per_pixel': float(hairs_per_pixel), 'hair_pixels': float(hair_pixels),
            'silhouette': float(silhouette), 'margin': float(margin),
            'origin': list(cam.origin),
            'forward': list(cam.forward), 'right': list(cam.right), 'up': list(cam.up),
            'tan_half_x': cam.tan_half_x, 'tan_half_y': cam.tan_half_y, 'width': cam.width}


def jit_variant(mi):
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


def strand_normalization(multiple_scattering):
    """The hybrid's strand hair: the energy-conserving ``fibre`` hair where the coat
    adds multiple scattering (that is the light its term returns, bounced between
    fibres), Goldman's ``goldman`` hair where it does not (single scattering)."""
    return 'fibre' if multiple_scattering else 'goldman'


def kept_roots(cam, full, density, radius, seed, **kw):
    """The roots of ``full`` (Strands of the whole coat) the strands keep: each with
    probability w, its strand weight for ``cam`` (a JIT variant)."""
    from . import strands as S
    keep = np.zeros(len(full), bool)
    if len(full):
        w = np.array(strand_weight(cam, mi.Point3f(full.roots.T), mi.Vector3f(full.normals.T),
                                   density, radius, **kw))
        keep = np.random.default_rng(seed + 1).random(len(full)) < np.broadcast_to(
            w, (len(full),))
    return S.Strands(full.roots[keep], full.tangents[keep], full.length, full.radius_base,
                     full.radius_tip, full.seconds, full.normals[keep])


def split_options(length):
    """The strand_weight options of the hybrid: Goldman's criteria at one hair per
    pixel, the outline below |N.V| = 0.2, the coat seen within MARGIN_LENGTHS hair
    lengths of the frame."""
    return dict(hairs_per_pixel=1.0, hair_pixels=1.0, silhouette=0.2,
                margin=MARGIN_LENGTHS * length)


def hybrid_scene(fur_scene, shape_key, workdir, seed=0, hairs_per_pixel=1.0,
                 hair_pixels=1.0, silhouette=0.2, normalization=None, tangent=None):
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
                      **({} if tangent is None else {'tangent': tangent}))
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


def _constant(coat, shape, name):
    """The value of the coat's parameter ``name``, which the hybrid needs constant."""
    tex = coat.texture(name)
    if tex.is_spatially_varying():
        raise FakeFurError(f'fakefur: the hybrid on {shape_name(shape)} needs a constant '
                           f'"{name}" (it grows strands of one {name}); this coat gives a '
                           f'texture')
    return float(dr.slice(tex.mean()))


def _plan(scene, seed):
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


def hybrid_strands(scene, source=None, seed=0):
    """The strands of the coats in ``scene`` that ask for ``hybrid``, as (name, shape)
    pairs to add to it; each such coat gets its share of the density
    (split_density). In a scalar variant the split is planned on ``source()``, the
    same scene loaded in the variant's JIT twin (:func:`jit_variant`): growing strands
    takes arrays of points."""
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
    with tempfile.TemporaryDirectory(prefix='fakefur_hybrid_') as tmp:
        for i, kept, share in plans:
            shape = shapes[i]
            coat = shape.bsdf()
            coat.split_density(mi.load_dict(share))
            if not len(kept):
                continue
            curve, tangents = os.path.join(tmp, f'{i}.txt'), os.path.join(tmp, f'{i}.npy')
            S.write(kept, curve, tangents)
            # the curve file and the directions are read as the shape loads
            hair = {name: coat.texture(name) for name in STRAND_PARAMS}
            out.append(((shape.id() or f'shape_{i}') + '_strands', mi.load_dict({
                'type': 'linearcurve', 'filename': curve,
                'bsdf': dict(hair, type='fakefur_strand', tangents=tangents,
                             normalization=strand_normalization(
                                 coat.multiple_scattering))})))
    return out
