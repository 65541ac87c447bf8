"""
.. _texture-fakefur_hybrid:

The fake fur's share of a coat split with strands (:monosp:`fakefur_hybrid`)
----------------------------------------------------------------------------

.. pluginparameters::

 * - density
   - |float|
   - D, the whole coat's hairs per unit area of skin (strands and fake fur).
 * - radius
   - |float|
   - The hair's mean radius, for the width criterion.
 * - hairs_per_pixel, hair_pixels
   - |float|
   - Strands where fewer roots than this fall in a pixel's footprint on the skin, or
     where a hair is wider than this many pixels. (Default: 1, 1)
 * - silhouette
   - |float|
   - Strands where |N.V| is below this (the outline); 0 grows none there. (Default: 0.2)
 * - margin
   - |float|
   - The world distance around the frame where the coat counts as seen. (Default: 0)
 * - origin, forward, right, up
   - |vector|
   - The perspective camera the coat is split for: its position and unit axes.
 * - tan_half_x, tan_half_y, width
   - |float|, |int|
   - The camera's half field of view (tangents) and its film's width in pixels.

For one camera, :py:func:`strand_weight` says how much of the coat at a skin point must
be explicit strands, w: 1 where single hairs are resolved or where the coat is in
silhouette, 0 where neither holds, with a smooth ramp between (a factor 4 in hairs per
pixel and in width, a factor 2 in |N.V|); only where the camera sees (in its frustum,
facing it or at the outline). This texture is the fake fur's share of the density,
(1 - w) D; the strands that the loaders grow for a coat with ``hybrid``
(``fakefur_mi/hybrid.py``) have w D, so the two opacities combine to the full coat's.
A coat takes the texture along its incoming path (:py:meth:`along_path`): the mean of
w over the roots under the path, so that the strands the path meets and the fake fur
add up to the full coat's there too. The loaders write it (:py:func:`hybrid_texture`);
a scene rarely names it by hand.

.. tabs::

    .. code-tab:: xml

        <texture type="fakefur_hybrid" name="density">
            <float name="density" value="6000"/>
            <float name="radius" value="3e-4"/>
            <vector name="origin" value="22, 6, -15"/>
            <vector name="forward" value="-0.67, -0.23, 0.70"/>
            <vector name="right" value="0.72, 0, 0.69"/>
            <vector name="up" value="-0.16, 0.97, 0.17"/>
            <float name="tan_half_x" value="0.364"/>
            <float name="tan_half_y" value="0.228"/>
            <integer name="width" value="640"/>
        </texture>

    .. code-tab:: python

        'density': {'type': 'fakefur_hybrid', 'density': 6000.0, 'radius': 3e-4,
                    'origin': [22, 6, -15], 'forward': [-0.67, -0.23, 0.70],
                    'right': [0.72, 0, 0.69], 'up': [-0.16, 0.97, 0.17],
                    'tan_half_x': 0.364, 'tan_half_y': 0.228, 'width': 640}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence
from types import ModuleType

import drjit as dr
import numpy as np

import mitsuba as mi

from . import PluginBase, variant_class
from ..model.curved import curved_path
from ..model.split import with_density
from ..model.core import FurParams

RAMP = 4.0        # the resolved criteria fade over a factor 4
SIL_RAMP = 2.0    # the silhouette over a factor 2 in |N.V|
FRAME_MARGIN = 0.05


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
    def from_dict(cls, sensor: Mapping[str, Any]) -> Camera:
        """From a perspective sensor's dict (:meth:`from_sensor` of it loaded)."""
        if sensor.get('type') != 'perspective':
            raise ValueError('hybrid: the camera must be a perspective sensor')
        return cls.from_sensor(mi.load_dict(sensor))

    @classmethod
    def from_sensor(cls, sensor: mi.Sensor) -> Camera:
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

    def pixel_size(self, distance: float) -> float:
        """The side of a pixel at ``distance`` along the view axis."""
        return 2.0 * distance * self.tan_half_x / self.width


def _ramp_down(x: mi.Float, lo: float, hi: float) -> mi.Float:
    """1 below lo, 0 above hi, linear in log x between."""
    return dr.clip((math.log(hi) - dr.log(dr.maximum(x, 1e-30))) / math.log(hi / lo),
                   0.0, 1.0)


def in_frame(cam: Camera, p: mi.Point3f, margin: float = 0.0) -> tuple[mi.Bool, mi.Float]:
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


def strand_weight(cam: Camera, p: mi.Point3f, n: mi.Vector3f, density: mi.Float,
                  radius: mi.Float, hairs_per_pixel: float = 1.0, hair_pixels: float = 1.0,
                  silhouette: float = 0.2, margin: float = 0.0) -> mi.Float:
    """w in [0, 1]: the share of the coat at skin points p (normals n, Dr.Jit
    vectors, world space) that must be strands for ``cam``; ``density`` D and the
    hair's mean ``radius`` there. ``silhouette`` 0 grows none for the outline.
    ``margin``: the world distance around the frame where the coat counts as seen
    (hairs rooted there reach into a close-up and shadow it: fakefur_mi.hybrid.MARGIN_LENGTHS
    hair lengths in the loaders)."""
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


class FakeFurHybridTexture(PluginBase):
    """The methods of the ``fakefur_hybrid`` texture: (1 - w) D, the fake fur's share of
    the density; a fakefur coat takes it along its incoming path (along_path)."""

    def __init__(self, props: mi.Properties) -> None:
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
    def camera(self) -> Camera:
        """The Camera the coat is split for."""
        return self.m_cam

    @property
    def full_density(self) -> float:
        """D, the density of the whole coat (strands and fake fur)."""
        return self.m_density

    def weight(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.Float:
        return strand_weight(self.m_cam, si.p, si.sh_frame.n, self.m_density,
                             self.m_radius, self.m_hpp, self.m_px, self.m_sil,
                             self.m_margin)

    def eval_1(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.Float:
        return dr.select(active, self.m_density * (1.0 - self.weight(si, active)), 0.0)

    def along_path(self, si: mi.SurfaceInteraction3f, p: FurParams, v: mi.Vector3f,
                   active: mi.Bool = True) -> mi.Float:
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

    def eval(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.Color3f:
        return mi.Color3f(self.eval_1(si, active))

    def mean(self) -> float:
        return self.m_density

    def as_dict(self) -> dict[str, Any]:
        """This texture as the dict that loads it (:func:`hybrid_texture`): what
        ``fakefur layer`` writes for Mitsuba's own loaders."""
        return hybrid_texture(self.m_cam, self.m_density, self.m_radius, self.m_hpp,
                              self.m_px, self.m_sil, self.m_margin)

    def traverse(self, callback: mi.TraversalCallback) -> None:
        pass

    def parameters_changed(self, keys: Sequence[str] = ()) -> None:
        pass

    def to_string(self) -> str:
        return (f'FakeFurHybrid[density = {self.m_density}, hairs_per_pixel = {self.m_hpp}, '
                f'hair_pixels = {self.m_px}, silhouette = {self.m_sil}]')


def make_hybrid_texture_class(mi: ModuleType) -> type:
    """The ``fakefur_hybrid`` texture class for the active Mitsuba variant."""
    return variant_class(mi.Texture, FakeFurHybridTexture, 'FakeFurHybrid')


def hybrid_texture(cam: Camera, density: float, radius: float, hairs_per_pixel: float = 1.0,
                   hair_pixels: float = 1.0, silhouette: float = 0.2,
                   margin: float = 0.0) -> dict[str, Any]:
    """The dict of a ``fakefur_hybrid`` texture for ``cam``."""
    return {'type': 'fakefur_hybrid', 'density': float(density), 'radius': float(radius),
            'hairs_per_pixel': float(hairs_per_pixel), 'hair_pixels': float(hair_pixels),
            'silhouette': float(silhouette), 'margin': float(margin),
            'origin': list(cam.origin),
            'forward': list(cam.forward), 'right': list(cam.right), 'up': list(cam.up),
            'tan_half_x': cam.tan_half_x, 'tan_half_y': cam.tan_half_y, 'width': cam.width}
