"""
.. _bsdf-fakefur:

Fake fur (:monosp:`fakefur`)
----------------------------

.. pluginparameters::

 * - hair_color
   - |spectrum| or |texture|
   - C_h, colour of the hair, decoded to linear. (Default: sRGB (209, 146, 117))
   - |exposed|, |differentiable|
 * - skin_color
   - |spectrum| or |texture|
   - C_s, colour of the skin, decoded to linear. (Default: sRGB (255, 182, 193))
   - |exposed|, |differentiable|
 * - specular_color
   - |spectrum| or |texture|
   - C_p, colour of the hair highlight. (Default: 1)
   - |exposed|, |differentiable|
 * - kd, ks
   - |float| or |texture|
   - K_d, K_s: hair diffuse and highlight coefficients. (Default: 0.5, 0.5)
   - |exposed|, |differentiable|
 * - exponent
   - |float| or |texture|
   - p >= 0, the highlight exponent. (Default: 20)
   - |exposed|, |differentiable|
 * - kd_skin
   - |float| or |texture|
   - K_skin, skin diffuse coefficient. (Default: 1)
   - |exposed|, |differentiable|
 * - density
   - |float| or |texture|
   - D >= 0, hairs per unit skin area. (Default: 1)
   - |exposed|, |differentiable|
 * - hair_area
   - |float| or |texture|
   - A_h >= 0, side-on silhouette area of one hair. (Default: 0.15)
   - |exposed|, |differentiable|
 * - length, radius_base, radius_tip
   - |float| or |texture|
   - l, r_b, r_t >= 0: instead of hair_area, A_h = l (r_b + r_t); all three together.
     (Default: none, none, none)
   - |exposed|, |differentiable|
 * - hair_count
   - |int| or |float|
   - n_i, hairs in the region: 0 (the n -> infinity limit) or >= 1. (Default: 100)
   - |exposed|
 * - tangent
   - |vector|, |rgb| or |texture|
   - T, mean hair direction, normalised before use; three raw components (a
     ``mesh_attribute`` texture for a per-vertex direction). (Default: (1, 1, 3))
   - |exposed|, |differentiable|
 * - tangent_space
   - |string|
   - ``local``: T in the shading frame (x along dp/du, z the normal); ``world``: T
     in world space; ``comb``: T is a world-space comb direction, projected into the
     skin and lifted out of it by ``lift`` (smooth wherever the shading normal is,
     so meshes without UVs need no preprocessing). (Default: local)
 * - lift
   - |float| or |texture|
   - degrees in [0, 90], with ``tangent_space`` ``comb`` only: the angle of the hair
     out of the skin. (Default: 20)
   - |exposed|, |differentiable|
 * - spread
   - |float| or |texture|
   - sigma, degrees in [0, 30]: the hairs' directions spread about ``tangent`` (von
     Mises-Fisher, concentration 1 / sigma^2; docs/MODEL.md); 0: all along it.
     (Default: 0)
   - |exposed|, |differentiable|
 * - multiple_scattering
   - |bool|
   - Energy conservation: the light that single scattering loses to shadowing comes
     back as multiply scattered light, coloured by the bounces (docs/MODEL.md);
     ``false`` is Goldman's single-scattering model exactly. (Default: true)
 * - hair_shadow
   - |string|
   - ``depth``: the hair seen from E lit through the coat above its depth (the first
     hair at a depth with the density x_E e^(-x_E u), docs/MODEL.md); ``goldman``:
     Goldman's 1 - s alpha(L), the case study's model as written. (Default: depth)
 * - shell
   - |bool|
   - The fur layer past the skin: the loaders (``fakefur_mi.load_file``,
     ``fakefur_mi.load_dict``, the ``fakefur`` command) grow an offset shell of the
     hairs' height over the shape, where rays that pass the skin meet hairs
     (``fakefur_shell``; needs ``length``; ``path``/``prb`` become
     ``volpath``/``prbvolpath``). Mitsuba's own loaders cannot add a shape: there the
     coat renders without it and warns once. (Default: false)
 * - hybrid
   - |bool|
   - The hybrid for the scene's camera (its first sensor, perspective): the loaders
     (as for ``shell``) grow explicit strands (``fakefur_strand``, ``fibre`` hair with
     ``multiple_scattering``, else ``goldman``) where the camera resolves single hairs
     or sees the coat in silhouette, and leave this coat the rest of the density
     (docs/MODEL.md, "The hybrid"). Needs ``length`` and the radii, and constant
     density, length, radii and hair parameters; not with ``shell``; ``curved``
     defaults to true with it. Mitsuba's own loaders: no strands, and a warning.
     (Default: false)
 * - curved
   - |bool|
   - Curved skin: the loaders (as for ``shell``) measure the skin's curvature (per
     vertex on meshes, from the vertex normals; 1/R on spheres and cylinders) and give
     it to ``curvature`` and ``curvature_shear``. Mitsuba's own loaders: nothing.
     True unless given where the coat has ``hybrid``. (Default: false)
 * - curvature
   - |vector| or |texture|
   - The skin's shape operator in world space, its diagonal (K_xx, K_yy, K_zz), in
     1 / scene units (a unit sphere: (1, 1, 1)): alpha(V) counts the hairs along the
     path from the skin to the top of the layer over skin of that curvature, which
     leaves the layer sooner than over flat skin, most at grazing (docs/MODEL.md,
     "Curved skin"; needs ``length``). Zero is Goldman's flat skin. (Default: (0, 0, 0))
   - |exposed|
 * - curvature_shear
   - |vector| or |texture|
   - The rest of the shape operator, (K_yz, K_xz, K_xy). (Default: (0, 0, 0))
   - |exposed|
 * - hair_divergence
   - |float| or |texture|
   - delta = div T_t, the surface divergence of the tangential part of the hair
     direction, in 1 / scene units, with ``curvature``: the hairs over a point grew
     from roots behind it, spread apart (delta > 0) or drawn together (delta < 0) on
     their way, so alpha(V) counts max(1 - delta t, 0) of them at a distance t along
     the hair (docs/MODEL.md, "The hair field's divergence"). The loaders give it, for
     ``curved``, to coats whose tangent is a world-space mesh attribute. (Default: 0)
   - |exposed|
 * - shadow
   - |float| or |texture|
   - s in [0, 1], strength of hair-on-hair shadowing: with ``depth``, the light's
     optical depth times 2 s (1/2: the coat's own). (Default: 0.5)
   - |exposed|, |differentiable|
 * - reflect, transmit
   - |float| or |texture|
   - rho_r, rho_t: back- and forward-scattering weights of a hair. (Default: 1, 1)
   - |exposed|, |differentiable|
 * - surface_attenuation
   - |float| or |texture|
   - d in [0, 1], how much hair darkens where the skin turns from the light. (Default: 1)
   - |exposed|, |differentiable|
 * - surface_cos_min, surface_cos_max
   - |float| or |texture|
   - w_min <= w_max, the N.L range over which that darkening fades in. (Default: 0, 0.25)
   - |exposed|, |differentiable|

Goldman's *Fake Fur Rendering* (SIGGRAPH 97): the expected look of a sparse coat
of hairs over a Lambertian skin, from the statistics of one reference hair. The
fur hides a fraction alpha(E) of the skin seen from the viewer and alpha(L) of
the skin seen from the light; the hair itself is shaded with Kajiya-Kay diffuse
and highlight terms, weighted for back- versus forward-scattering and darkened
by hair-on-hair shadows. The formulas are those of MODEL.md, in
:py:mod:`fakefur_mi.model.core`. The BSDF is one-sided and, as in Goldman, not
reciprocal; it has a diffuse component (skin and hair diffuse, index 0) and a
glossy one (the hair highlight, index 1), and importance-samples a mixture of a
cosine lobe and the highlight cone.

.. tabs::

    .. code-tab:: xml
        :name: fakefur

        <bsdf type="fakefur">
            <rgb name="hair_color" value="0.638, 0.287, 0.178"/>
            <float name="density" value="10"/>
            <float name="hair_area" value="0.15"/>
            <integer name="hair_count" value="100"/>
            <string name="tangent_space" value="comb"/>
            <vector name="tangent" value="-1, 0, 0"/>
            <float name="lift" value="20"/>
        </bsdf>

    .. code-tab:: python

        'type': 'fakefur',
        'hair_color': {'type': 'rgb', 'value': [0.638, 0.287, 0.178]},
        'density': 10.0,
        'hair_area': 0.15,
        'hair_count': 100,
        'tangent_space': 'comb',
        'tangent': [-1, 0, 0],
        'lift': 20.0
"""

from __future__ import annotations

import difflib
import re
from types import ModuleType
from typing import Any, Iterable, Optional, Sequence

import drjit as dr

import mitsuba as mi

from . import PluginBase, variant_class
from ..llvm import check_llvm
from ..mesh import mesh_attributes
from ..model import coat
from ..model.core import (TINY, FurParams, comb_tangent, hair_area, reference_tangent,
                          spread_variance)
from ..model.split import HybridShare
from ..params import (ALL_PARAMS, COLOR_PARAMS, DEFAULT_HAIR_COUNT,
                      DEFAULT_HAIR_SHADOW, DEFAULT_MULTIPLE_SCATTERING, DEFAULT_TANGENT,
                      DEFAULT_TANGENT_SPACE, FLOAT_PARAMS, GEOMETRY_PARAMS,
                      LAYER_HEIGHT_PARAMS, FakeFurError, check_hair_count,
                      check_hair_shadow, check_range, check_surface_cos, check_tangent_space,
                      shape_name, srgb8_to_linear)


def texture_range(mi: ModuleType, tex: mi.Texture) -> Optional[tuple[float, float]]:
    """(min, max) of a float texture's stored values, or None where none are stored.

    Reads the 'value' / 'data' parameters that uniform, bitmap and checkerboard
    textures expose; cheap (one pass over a bitmap's data), exact for those.
    """
    import numpy as np
    lo, hi = None, None
    params = mi.traverse(tex)
    for key in params.keys():
        if key.split('.')[-1] not in ('value', 'data'):
            continue
        arr = np.asarray(params[key], dtype=np.float64).ravel()
        if arr.size == 0:
            continue
        a, b = float(arr.min()), float(arr.max())
        lo = a if lo is None else min(lo, a)
        hi = b if hi is None else max(hi, b)
    return None if lo is None or hi is None else (lo, hi)


def color_texture(mi: ModuleType, props: mi.Properties, name: str) -> mi.Texture:
    """The texture of colour parameter ``name``: given, or its (sRGB 8-bit) default."""
    default = COLOR_PARAMS[name][0]
    if name in props:
        return props.get_texture(name)
    if isinstance(default, tuple):  # an sRGB 8-bit default
        return mi.load_dict({'type': 'srgb', 'color': srgb8_to_linear(*default)})
    return props.get_texture(name, default)


def float_texture(mi: ModuleType, props: mi.Properties, name: str) -> mi.Texture:
    """The texture of float parameter ``name``; a given one's values range-checked."""
    default, lo, hi = FLOAT_PARAMS[name][:3]
    given = name in props
    tex = props.get_texture(name) if default is None else props.get_texture(name, default)
    if given:
        rng = texture_range(mi, tex)
        if rng is not None:
            kind = 'value' if tex.class_name() == 'UniformSpectrum' else 'texture value'
            check_range(name, lo, hi, rng[0], rng[1], kind)
    return tex


def nearest(name: str, names: Iterable[str]) -> Optional[str]:
    """The known name nearest to a misspelt one, or None."""
    close = difflib.get_close_matches(name, sorted(names), n=1, cutoff=0.6)
    return close[0] if close else None


def check_known(keys: Iterable[str]) -> None:
    """Mitsuba's 'unreferenced property' error, raised at once with the nearest name."""
    for key in keys:
        if key not in ALL_PARAMS:
            close = nearest(key, ALL_PARAMS)
            raise FakeFurError(f'fakefur: unreferenced property "{key}"' +
                               (f' (did you mean "{close}"?)' if close else
                                '; fakefur takes ' + ', '.join(ALL_PARAMS)))


def check_tangent_texture(mi: ModuleType, tex: mi.Texture, space: str) -> Optional[str]:
    """Check a tangent texture at load time; the mesh attribute it reads, if any.

    A tangent needs three components: a texture whose eval_3 Mitsuba does not
    implement (a checkerboard, say) is refused here rather than at the first render.
    A mesh attribute in the local frame is almost always a mistake (per-vertex
    directions are world-space): a warning names the fix.
    """
    cls = tex.class_name()
    if cls == 'MeshAttribute':
        m = re.search(r'name = "([^"]*)"', str(tex))
        name = m.group(1) if m else None
        if space == 'local':
            mi.Log(mi.LogLevel.Warn,
                   f'fakefur: the tangent is the mesh attribute "{name}" in the local '
                   'shading frame (x along dp/du, which jumps from triangle to triangle on '
                   'meshes without UVs); per-vertex hair directions are world-space: give '
                   '<string name="tangent_space" value="world"/>')
        return name
    check_three_channels(mi, tex, 'tangent')
    return None


def check_three_channels(mi: ModuleType, tex: mi.Texture, name: str) -> None:
    """Refuse a texture whose eval_3 Mitsuba does not implement (a checkerboard, say)."""
    try:
        tex.eval_3(dr.zeros(mi.SurfaceInteraction3f))
    except Exception:
        raise FakeFurError(f'fakefur: "{name}" needs three components per point, and a '
                           f'{tex.class_name()} texture gives one; use a <vector>, an RGB '
                           'bitmap or a mesh_attribute') from None


def vector_param(mi: ModuleType, props: mi.Properties, name: str,
                 default: Optional[Sequence[float]]
                 ) -> tuple[Optional[mi.Vector3f], Optional[mi.Texture]]:
    """(opaque Vector3f, None) for a 3-vector property, (None, texture) for a texture."""
    t = props.get(name, default)
    if isinstance(t, mi.Texture):
        return None, t
    try:
        comps = [float(c) for c in t]
    except (TypeError, ValueError):
        comps = []
    if len(comps) != 3:
        raise FakeFurError(f'fakefur: "{name}" must be a 3-vector (<vector>, <rgb>) or a '
                           f'texture, got {t!r}')
    return dr.opaque(mi.Vector3f, comps), None


_SECOND_BSDF: dict[str, Any] = {}  # variant -> a null BSDF kept alive (keep_a_second_bsdf)


def keep_a_second_bsdf(mi: ModuleType) -> None:
    """Keep one more BSDF alive in the process, in JIT variants: a ``null`` BSDF, never
    on a shape. Where a process has a single BSDF, Dr.Jit compiles the call on BSDFs as
    a direct call that LLVM inlines into the integrator's loop and that runs for every
    packet of lanes; with two or more it is a loop over the instances that a packet's
    lanes hold, which skips the packets that hold none. With the coat's large kernel
    the first cost a fakefur sphere alone in its process 1.8x the render time of the
    second (kernel time, benchmarks/overhead.py; Mitsuba's principled, 1.14x). The
    null BSDF's own call is never made: no lane holds it."""
    variant = mi.variant()
    if variant not in _SECOND_BSDF:
        _SECOND_BSDF[variant] = mi.load_dict({'type': 'null'})


def inactive(active: mi.Bool) -> bool:
    """True where a scalar variant's lane is masked off (a Python bool), as Mitsuba's
    C++ BSDFs return at once for ``dr::none_or<false>(active)``: the interaction may
    then be invalid (the fur layer's skin where its chord missed it), and its textures
    must not be read (a mesh attribute of no shape). JIT masks never are."""
    return isinstance(active, bool) and not active


class FakeFurBSDF(PluginBase):
    """The methods of the ``fakefur`` BSDF; :func:`make_fakefur_class` makes them a
    subclass of the active variant's ``mi.BSDF``."""

    is_fur_coat = True

    # -- loading, one function per group of properties -----------------------

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        check_llvm(mi.variant())
        check_known(props.keys())
        self._load_options(props)
        self._load_textures(props)
        self._load_hair_count(props)
        self._load_tangent(props)
        self._load_skin_shape(props)
        self.m_components = [self.FLAGS_DIFFUSE, self.FLAGS_GLOSSY]
        self.m_flags = self.FLAGS_DIFFUSE | self.FLAGS_GLOSSY

    def _load_options(self, props: mi.Properties) -> None:
        """The hair's geometry or its area, multiple scattering, the layer, the
        tangent's space."""
        geometry = [n for n in GEOMETRY_PARAMS if n in props]
        if geometry and 'hair_area' in props:
            raise FakeFurError('fakefur: give either "hair_area" or "length", '
                               '"radius_base" and "radius_tip", not both')
        if geometry and len(geometry) != len(GEOMETRY_PARAMS):
            missing = [n for n in GEOMETRY_PARAMS if n not in geometry]
            raise FakeFurError('fakefur: "length", "radius_base" and "radius_tip" '
                               'go together; missing ' +
                               ', '.join(f'"{n}"' for n in missing))
        self.m_use_geometry = bool(geometry)
        self.m_multiple_scattering = bool(props.get('multiple_scattering',
                                                    DEFAULT_MULTIPLE_SCATTERING))
        self.m_hair_shadow = props.get('hair_shadow', DEFAULT_HAIR_SHADOW)
        check_hair_shadow(self.m_hair_shadow)
        # the fur layer past the skin: grown by the loaders (fakefur_mi.load), which
        # call mark_layer_grown; a later change of its height is warned about once
        self.m_shell = bool(props.get('shell', False))
        self.m_layer_grown = self.m_layer_warned = False
        # the hybrid's strands: grown by the loaders (fakefur_mi.hybrid), which give the
        # coat its share of the density through split_density
        self.m_hybrid = bool(props.get('hybrid', False))
        self.m_split = self.m_split_warned = False
        if self.m_hybrid and self.m_shell:
            raise FakeFurError('fakefur: "hybrid" does not combine with "shell": the '
                               'hybrid\'s silhouette strands stand in for the fur layer')
        if self.m_hybrid and not geometry:
            raise FakeFurError('fakefur: "hybrid" grows strands, which need "length", '
                               '"radius_base" and "radius_tip" (this coat gives '
                               '"hair_area")')
        self.m_tangent_space = props.get('tangent_space', DEFAULT_TANGENT_SPACE)
        check_tangent_space(self.m_tangent_space)
        if 'lift' in props and self.m_tangent_space != 'comb':
            raise FakeFurError('fakefur: "lift" applies only with tangent_space "comb" '
                               f'(this one is "{self.m_tangent_space}")')

    def _load_textures(self, props: mi.Properties) -> None:
        """The colour and float textures that the coat's options use, range-checked."""
        self.m_textures = {name: color_texture(mi, props, name) for name in COLOR_PARAMS}
        for name in FLOAT_PARAMS:
            if name in GEOMETRY_PARAMS and not self.m_use_geometry:
                continue
            if name == 'hair_area' and self.m_use_geometry:
                continue
            if name == 'lift' and self.m_tangent_space != 'comb':
                continue
            if name == 'spread' and name not in props:  # today's coat: all along T
                continue
            self.m_textures[name] = float_texture(mi, props, name)
        cos_lo = texture_range(mi, self.m_textures['surface_cos_min'])
        cos_hi = texture_range(mi, self.m_textures['surface_cos_max'])
        if cos_lo is not None and cos_hi is not None:
            check_surface_cos(cos_lo[1], cos_hi[0])

    def _load_hair_count(self, props: mi.Properties) -> None:
        n = props.get('hair_count', DEFAULT_HAIR_COUNT)
        check_hair_count(float(n))
        # scalar variants: Mitsuba's traversal takes Dr.Jit arrays only, not floats
        self.m_scalar = mi.Float is float
        if not self.m_scalar:
            keep_a_second_bsdf(mi)
        self.m_hair_count = (dr.scalar.ArrayXf([float(n)]) if self.m_scalar
                             else dr.opaque(mi.Float, float(n)))

    def _load_tangent(self, props: mi.Properties) -> None:
        self.m_tangent, self.m_tangent_tex = vector_param(mi, props, 'tangent',
                                                          DEFAULT_TANGENT)
        self.m_tangent_attribute = (None if self.m_tangent_tex is None else
                                    check_tangent_texture(mi, self.m_tangent_tex,
                                                          self.m_tangent_space))

    def _load_skin_shape(self, props: mi.Properties) -> None:
        """Curved skin (docs/MODEL.md): the world-space shape operator, or None (flat),
        and the hair field's divergence over it, or None."""
        # the hybrid's halves agree over curved skin, and its split follows the path there
        self.m_curved = bool(props.get('curved', self.m_hybrid))
        self.m_curvature: Optional[tuple[tuple[Any, Any], tuple[Any, Any]]] = None
        self.m_curvature_given = 'curvature' in props or 'curvature_shear' in props
        if self.m_curvature_given:
            self.set_curvature(*(vector_param(mi, props, name, (0.0, 0.0, 0.0))
                                 for name in ('curvature', 'curvature_shear')))
        self.m_divergence = None
        self.m_divergence_given = 'hair_divergence' in props
        if self.m_divergence_given:
            if not (self.m_curved or self.m_curvature_given):
                raise FakeFurError('fakefur: "hair_divergence" counts the hairs over '
                                   'curved skin: give "curved" true or "curvature" too')
            self.set_divergence(props.get_texture('hair_divergence', 0.0))

    # -- the coat's interface to the loaders, the layer, the fit and the view --

    @property
    def has_hair_geometry(self) -> bool:
        """Whether the coat gives the hair's length and radii (the layer and curved
        skin need them) rather than its area."""
        return self.m_use_geometry

    def has_texture(self, name: str) -> bool:
        """Whether the coat reads parameter ``name`` (a texture) with its options."""
        return name in self.m_textures

    def texture(self, name: str) -> mi.Texture:
        """The texture of parameter ``name`` (KeyError where the coat has none)."""
        return self.m_textures[name]

    @property
    def multiple_scattering(self) -> bool:
        """Whether the coat adds the multiply scattered light (``multiple_scattering``)."""
        return self.m_multiple_scattering

    @property
    def wants_layer(self) -> bool:
        """Whether the coat asks for the fur layer past the skin (``shell``)."""
        return self.m_shell

    @property
    def layer_grown(self) -> bool:
        """Whether a loader has grown this coat's fur layer."""
        return self.m_layer_grown

    def _say_no_layer(self) -> None:
        """Warn once that the coat asks for the fur layer and renders without it: a scene
        loaded by Mitsuba's own loaders, which cannot add the shell. Said when the coat
        is first evaluated (as a render traces it), after any loader of the package
        would have grown the layer."""
        if not self.m_layer_warned:
            self.m_layer_warned = True
            # a BSDF knows no shape; one nested without an id has the id ""
            name = f'the coat "{self.id()}"' if self.id() else 'a coat without an id'
            mi.Log(mi.LogLevel.Warn,
                   f'fakefur: {name} asks for the fur layer ("shell"), '
                   'which this scene has not got: Mitsuba\'s own loaders cannot add its '
                   'shell. Load the scene with fakefur_mi.load_file / load_dict (or '
                   'fakefur_mi.prepare), or render it with the fakefur command')

    @property
    def wants_hybrid(self) -> bool:
        """Whether the coat asks for the hybrid's strands (``hybrid``)."""
        return self.m_hybrid

    @property
    def split(self) -> bool:
        """Whether a loader has split this coat between strands and fake fur."""
        return self.m_split

    def split_density(self, share: mi.Texture) -> None:
        """Said by the loaders once the hybrid's strands are grown: the coat's density
        becomes ``share`` (a ``fakefur_hybrid`` texture, the fake fur's part of it)."""
        self.m_textures['density'] = share
        self.m_split = True

    def hair_direction(self, si: mi.SurfaceInteraction3f,
                       active: mi.Bool = True) -> mi.Vector3f:
        """The hair's unit direction at si in world space (the strands' direction)."""
        return si.to_world(self._tangent(si, active))

    def _say_no_strands(self) -> None:
        """Warn once that the coat asks for the hybrid and renders without its strands,
        as _say_no_layer does for the layer."""
        if not self.m_split_warned:
            self.m_split_warned = True
            mi.Log(mi.LogLevel.Warn,
                   f'fakefur: the coat "{self.id()}" asks for the hybrid ("hybrid"), whose '
                   'strands this scene has not got: Mitsuba\'s own loaders cannot add '
                   'them, and the coat renders as fake fur alone. Load the scene with '
                   'fakefur_mi.load_file / load_dict, or render it with the fakefur '
                   'command')

    def mark_layer_grown(self) -> None:
        """Said by the loaders once the layer is grown: its height is fixed from then
        on, and a change of LAYER_HEIGHT_PARAMS is warned about."""
        self.m_layer_grown = True

    @property
    def wants_curvature(self) -> bool:
        """Whether the loaders are to measure the skin's curvature for this coat
        (``curved`` true, no ``curvature`` given)."""
        return self.m_curved and not self.m_curvature_given

    @property
    def curved(self) -> bool:
        """Whether the coat asks for curved skin (``curved``)."""
        return self.m_curved

    @property
    def has_divergence(self) -> bool:
        """Whether the coat counts the hair field's divergence (given or measured)."""
        return self.m_divergence is not None

    @property
    def divergence_given(self) -> bool:
        """Whether ``hair_divergence`` was given (the loaders then measure none)."""
        return self.m_divergence_given

    @property
    def tangent_space(self) -> str:
        return self.m_tangent_space

    @property
    def tangent_attribute(self) -> Optional[str]:
        """The mesh attribute that the tangent reads, or None."""
        return self.m_tangent_attribute

    def set_curvature(self, diagonal: tuple[Optional[mi.Vector3f], Optional[mi.Texture]],
                      shear: tuple[Optional[mi.Vector3f], Optional[mi.Texture]]) -> None:
        """Give the skin's shape operator: ``diagonal`` (K_xx, K_yy, K_zz) and
        ``shear`` (K_yz, K_xz, K_xy), each a (vector, texture) pair as
        vector_param returns (the loaders call this for ``curved``)."""
        if not self.m_use_geometry:
            raise FakeFurError('fakefur: "curvature" needs the layer\'s height, from '
                               'the hair length: give "length", "radius_base" and '
                               '"radius_tip" instead of "hair_area"')
        for name, (_, tex) in zip(('curvature', 'curvature_shear'), (diagonal, shear)):
            if tex is not None and tex.class_name() != 'MeshAttribute':
                check_three_channels(mi, tex, name)
        self.m_curvature = (diagonal, shear)

    def set_divergence(self, tex: mi.Texture) -> None:
        """Give the hair field's divergence (a float texture, 1 / scene units),
        which the coat uses over curved skin (the loaders call this for ``curved``
        coats whose hair direction is a world-space mesh attribute)."""
        if not self.m_use_geometry:
            raise FakeFurError('fakefur: "hair_divergence" needs the hair length: give '
                               '"length", "radius_base" and "radius_tip" instead of '
                               '"hair_area"')
        self.m_divergence = tex

    def check_shape(self, shape: mi.Shape) -> None:
        """Raise FakeFurError if ``shape`` lacks the mesh attribute the tangent reads."""
        name = self.m_tangent_attribute
        if name is None or shape.has_attribute(name):
            return
        have = mesh_attributes(mi, shape)
        raise FakeFurError(
            f'fakefur: the tangent reads the mesh attribute "{name}", which '
            f'{shape_name(shape)} does not have; it has ' +
            (', '.join(f'"{a}"' for a in have) if have else 'none') +
            (f' (did you mean "{close}"?)' if (close := nearest(name, have)) else ''))

    # -- parameters ----------------------------------------------------

    def traverse(self, callback: mi.TraversalCallback) -> None:
        for name, tex in self.m_textures.items():
            callback.put(name, tex, mi.ParamFlags.Differentiable)
        callback.put('tangent', self.m_tangent_tex if self.m_tangent_tex is not None
                     else self.m_tangent, mi.ParamFlags.Differentiable)
        callback.put('hair_count', self.m_hair_count, mi.ParamFlags.NonDifferentiable)
        if self.m_curvature is not None:
            for name, (value, tex) in zip(('curvature', 'curvature_shear'),
                                          self.m_curvature):
                callback.put(name, tex if tex is not None else value,
                             mi.ParamFlags.NonDifferentiable)
        if self.m_divergence is not None:
            callback.put('hair_divergence', self.m_divergence,
                         mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys: Sequence[str] = ()) -> None:
        moved = [k for k in LAYER_HEIGHT_PARAMS if k in keys]
        if self.m_layer_grown and moved and not self.m_layer_warned:
            self.m_layer_warned = True
            mi.Log(mi.LogLevel.Warn,
                   f'fakefur: "{moved[0]}" changed, but the fur layer ("shell") stays at '
                   'the height it was grown at when the scene loaded: load the scene '
                   'again to grow it anew')
        if 'hair_count' in keys or not keys:
            if self.m_scalar:
                check_hair_count(float(self.m_hair_count[0]))
            else:
                check_hair_count(float(dr.slice(self.m_hair_count)))
                dr.make_opaque(self.m_hair_count)
        if self.m_tangent is not None and ('tangent' in keys or not keys):
            dr.make_opaque(self.m_tangent)
        for name, (value, _) in zip(('curvature', 'curvature_shear'),
                                    self.m_curvature or ()):
            if value is not None and (name in keys or not keys):
                dr.make_opaque(value)

    def fur_params(self, si: mi.SurfaceInteraction3f, active: mi.Bool) -> FurParams:
        """The textures' values at si (what model.coat.eval_lobes reads);
        the fur layer (fakefur_shell) reads its hair here too."""
        if self.m_shell and not self.m_layer_grown:
            self._say_no_layer()
        if self.m_hybrid and not self.m_split:
            self._say_no_strands()
        tx = self.m_textures
        p = FurParams()
        p.hair_color = tx['hair_color'].eval(si, active)
        p.skin_color = tx['skin_color'].eval(si, active)
        p.specular_color = tx['specular_color'].eval(si, active)
        for name in ('kd', 'ks', 'exponent', 'kd_skin', 'density', 'shadow',
                     'reflect', 'transmit', 'surface_attenuation',
                     'surface_cos_min', 'surface_cos_max'):
            setattr(p, name, tx[name].eval_1(si, active))
        if self.m_use_geometry:
            self._geometry(p, si, active)
        else:
            p.hair_area = tx['hair_area'].eval_1(si, active)
        p.hair_count = self.m_hair_count[0] if self.m_scalar else self.m_hair_count
        p.multiple_scattering = self.m_multiple_scattering
        p.depth_shadow = self.m_hair_shadow == 'depth'
        p.tangent = self._tangent(si, active)
        if 'spread' in tx:
            p.spread = spread_variance(tx['spread'].eval_1(si, active))
        self._skin_shape(p, si, active)
        if hasattr(tx['density'], 'along_path'):  # fakefur_hybrid: the hybrid's share
            p.hybrid = HybridShare(lambda v: tx['density'].along_path(si, p, v, active),
                          tx['density'].full_density)
        return p

    def _curvature(self, si: mi.SurfaceInteraction3f,
                   active: mi.Bool) -> tuple[mi.Float, mi.Float, mi.Float]:
        """(k_xx, k_xy, k_yy): the world-space shape operator in si's shading frame."""
        assert self.m_curvature is not None  # a curved coat's
        d, o = (value if tex is None else mi.Vector3f(tex.eval_3(si, active))
                for value, tex in self.m_curvature)

        # K a, K symmetric with diagonal d and (K_yz, K_xz, K_xy) = o
        def apply(a: mi.Vector3f) -> mi.Vector3f:
            return mi.Vector3f(d.x * a.x + o.z * a.y + o.y * a.z,
                               o.z * a.x + d.y * a.y + o.x * a.z,
                               o.y * a.x + o.x * a.y + d.z * a.z)
        s, t = si.sh_frame.s, si.sh_frame.t
        ks = apply(s)
        return dr.dot(s, ks), dr.dot(t, ks), dr.dot(t, apply(t))

    def layer_params(self, si: mi.SurfaceInteraction3f, active: mi.Bool) -> FurParams:
        """What the fur layer needs at si: density, the geometry trio and hair_area,
        tangent (the coat has the trio: the layer is refused without it), and the
        skin's curvature and the hair field's divergence where the coat has them."""
        p = FurParams()
        p.density = self.m_textures['density'].eval_1(si, active)
        self._geometry(p, si, active)
        p.tangent = self._tangent(si, active)
        self._skin_shape(p, si, active)
        return p

    def _skin_shape(self, p: FurParams, si: mi.SurfaceInteraction3f, active: mi.Bool) -> None:
        """p.curvature (the skin's) and p.divergence (the hair field's) at si, where
        the coat has them (curved skin)."""
        if self.m_curvature is not None:
            p.curvature = self._curvature(si, active)
            if self.m_divergence is not None:
                p.divergence = self.m_divergence.eval_1(si, active)

    def _geometry(self, p: FurParams, si: mi.SurfaceInteraction3f, active: mi.Bool) -> None:
        """p.length, p.radius_base, p.radius_tip at si and A_h = l (r_b + r_t)."""
        tx = self.m_textures
        for name in GEOMETRY_PARAMS:
            setattr(p, name, tx[name].eval_1(si, active))
        p.hair_area = hair_area(p.length, p.radius_base, p.radius_tip)

    def _tangent(self, si: mi.SurfaceInteraction3f, active: mi.Bool) -> mi.Vector3f:
        t = self.m_tangent if self.m_tangent_tex is None else \
            mi.Vector3f(self.m_tangent_tex.eval_3(si, active))
        if self.m_tangent_space == 'world':
            t = si.to_local(t)
        elif self.m_tangent_space == 'comb':
            t = comb_tangent(si.to_local(t), self.m_textures['lift'].eval_1(si, active))
        return reference_tangent(t)

    def _enabled(self, ctx: mi.BSDFContext) -> tuple[bool, bool]:
        return (ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0),
                ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1))

    def _value(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, p: FurParams,
               wo: mi.Vector3f, enabled: tuple[bool, bool],
               active: mi.Bool) -> mi.UnpolarizedSpectrum:
        """eval: f(wi, wo) |cos wo| in radiance mode; in importance mode Mitsuba's
        adjoint, f*(wi, wo) |cos wo| with f*(wi, wo) = f(wo, wi): E is always the
        camera side (wo there), and the cosine is still that of wo."""
        importance = ctx.mode == mi.TransportMode.Importance
        e, l = (wo, si.wi) if importance else (si.wi, wo)
        diffuse, glossy = coat.eval_lobes(e, l, p)  # f(E, L) cos(L)
        value = dr.zeros(mi.UnpolarizedSpectrum)
        if enabled[0]:
            value += diffuse
        if enabled[1]:
            value += glossy
        if importance:  # f(wo, wi) cos(wi) -> f(wo, wi) cos(wo)
            value *= wo.z / dr.maximum(si.wi.z, TINY)
        front = active & (si.wi.z > 0) & (wo.z > 0)
        return dr.select(front, value, 0.0)

    def _pdf(self, si: mi.SurfaceInteraction3f, p: FurParams, wo: mi.Vector3f,
             enabled: tuple[bool, bool], active: mi.Bool) -> mi.Float:
        # the sampling density moves the noise, not the expectation: no gradient is
        # recorded through it (Mitsuba's AD integrators detach it too), so that
        # sample()'s weight differentiates as eval / detach(pdf)
        with dr.suspend_grad():
            pdf = coat.mixture_pdf(si.wi, wo, p, self._spec_prob(si, p, enabled))
            return dr.select(active & (si.wi.z > 0) & (wo.z > 0), pdf, 0.0)

    def _spec_prob(self, si: mi.SurfaceInteraction3f, p: FurParams,
                   enabled: tuple[bool, bool]) -> mi.Float:
        if not enabled[1]:
            return mi.Float(0.0)
        if not enabled[0]:
            return mi.Float(1.0)
        with dr.suspend_grad():  # a sampling choice: see _pdf
            return coat.specular_probability(si.wi, p)

    # -- BSDF interface --------------------------------------------------

    def eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
             active: mi.Bool = True) -> mi.UnpolarizedSpectrum:
        wo = mi.Vector3f(wo)  # plain lists too, as Mitsuba's C++ BSDFs accept
        enabled = self._enabled(ctx)
        if not (enabled[0] or enabled[1]) or inactive(active):
            return dr.zeros(mi.UnpolarizedSpectrum)
        p = self.fur_params(si, active)
        return self._value(ctx, si, p, wo, enabled, active)

    def pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
            active: mi.Bool = True) -> mi.Float:
        wo = mi.Vector3f(wo)
        enabled = self._enabled(ctx)
        if not (enabled[0] or enabled[1]) or inactive(active):
            return mi.Float(0.0)
        p = self.fur_params(si, active)
        return self._pdf(si, p, wo, enabled, active)

    def eval_pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                 active: mi.Bool = True) -> tuple[mi.UnpolarizedSpectrum, mi.Float]:
        wo = mi.Vector3f(wo)
        enabled = self._enabled(ctx)
        if not (enabled[0] or enabled[1]) or inactive(active):
            return dr.zeros(mi.UnpolarizedSpectrum), mi.Float(0.0)
        p = self.fur_params(si, active)
        return (self._value(ctx, si, p, wo, enabled, active),
                self._pdf(si, p, wo, enabled, active))

    def sample(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, sample1: mi.Float,
               sample2: mi.Point2f,
               active: mi.Bool = True) -> tuple[mi.BSDFSample3f, mi.UnpolarizedSpectrum]:
        sample1, sample2 = mi.Float(sample1), mi.Point2f(sample2)
        bs = dr.zeros(mi.BSDFSample3f)
        enabled = self._enabled(ctx)
        if not (enabled[0] or enabled[1]) or inactive(active):
            return bs, dr.zeros(mi.UnpolarizedSpectrum)
        p = self.fur_params(si, active)
        p_spec = self._spec_prob(si, p, enabled)
        wo, glossy, valid = coat.sample_mixture(si.wi, p, p_spec, sample1, sample2)
        active = active & valid & (si.wi.z > 0) & (wo.z > 0)  # not in place
        value = self._value(ctx, si, p, wo, enabled, active)
        pdf = self._pdf(si, p, wo, enabled, active)
        active = active & (pdf > 0)
        bs.wo = wo
        bs.pdf = dr.select(active, pdf, 0.0)
        bs.eta = 1.0
        bs.sampled_component = dr.select(glossy, mi.UInt32(1), mi.UInt32(0))
        # the sampled lobe's type, as Mitsuba's C++ BSDFs set it
        bs.sampled_type = dr.select(glossy, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                    mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        weight = value / dr.select(active, pdf, 1.0)
        return bs, dr.select(active, weight, 0.0)

    def to_string(self) -> str:
        lines = [f'  {k} = {v}' for k, v in self.m_textures.items()]
        tangent = self.m_tangent_tex if self.m_tangent_tex is not None else self.m_tangent
        lines += [f'  tangent = {tangent}', f'  tangent_space = {self.m_tangent_space}',
                  f'  multiple_scattering = {self.m_multiple_scattering}',
                  f'  hair_shadow = {self.m_hair_shadow}',
                  f'  shell = {self.m_shell}', f'  hybrid = {self.m_hybrid}',
                  f'  hair_count = {self.m_hair_count}']
        return 'FakeFur[\n' + ',\n'.join(lines) + '\n]'


def make_fakefur_class(mi: ModuleType) -> type:
    """The ``fakefur`` BSDF class for the active Mitsuba variant."""
    cls: Any = variant_class(mi.BSDF, FakeFurBSDF, 'FakeFur')
    # Anisotropic: the value turns with the tangent T; NonSymmetric: alpha(E) and
    # alpha(L) enter differently (not reciprocal). Mitsuba's hair BSDF sets both for
    # the same reasons.
    common = mi.BSDFFlags.FrontSide | mi.BSDFFlags.Anisotropic | mi.BSDFFlags.NonSymmetric
    cls.FLAGS_DIFFUSE = mi.BSDFFlags.DiffuseReflection | common
    cls.FLAGS_GLOSSY = mi.BSDFFlags.GlossyReflection | common
    return cls
