"""
.. _bsdf-fakefur_strand:

Fake fur's reference hair on explicit strands (:monosp:`fakefur_strand`)
------------------------------------------------------------------------

.. pluginparameters::

 * - hair_color
   - |spectrum| or |texture|
   - C_h, colour of the hair. (Default: sRGB (209, 146, 117), decoded to linear)
   - |exposed|, |differentiable|
 * - specular_color
   - |spectrum| or |texture|
   - C_p, colour of the highlight. (Default: 1.0)
   - |exposed|, |differentiable|
 * - kd, ks, exponent
   - |float| or |texture|
   - K_d, K_s, p: as in ``fakefur``. (Default: 0.5, 0.5, 20)
   - |exposed|, |differentiable|
 * - reflect, transmit
   - |float| or |texture|
   - rho_r, rho_t: as in ``fakefur``. (Default: 1.0, 1.0)
   - |exposed|, |differentiable|
 * - tangents
   - |string|
   - A ``.npy`` file of float32 (N, 3) world-space hair directions, one per curve
     segment of the shape (index = ``si.prim_index``), as ``fakefur_mi.strands`` writes.
 * - normalization
   - |string|
   - ``goldman``: MODEL.md's psi exactly, the hair that fakefur's single scattering
     shades (its integral over the sphere is about 2 K_d C_h + K_s); ``fibre``: the same
     hair renormalised as a fibre (docs/MODEL.md): its integral over the sphere is
     K_d C_h + K_s C_p for every direction, so multi-bounce strand renders conserve
     energy. (Default: ``goldman``)

The per-hair reflectance of ``fakefur``'s reference hair, psi = f_dir (psi_d +
psi_s) of MODEL.md, on explicit ``linearcurve`` strands, each shaded with its
own tangent. A strand is a thin fibre: it scatters into the whole sphere with
no cosine of the curve's normal (Kajiya-Kay's sin(T, L) plays that part) and no
f_surface; coverage and hair-on-hair and hair-on-skin shadows then come from the
geometry, so that a strand render differs from a ``fakefur`` one only by
geometry versus statistics. With ``normalization`` ``fibre`` it is the physically
based reference for multi-bounce renders. (Mitsuba's curves do not occlude rays
that start inside them, so a strand does not shadow itself.) ``goldman`` samples
the sphere uniformly; ``fibre`` a mixture of the uniform sphere and its highlight's
longitudinal lobe, drawn exactly, in proportion to the two lobes' albedos.

.. tabs::

    .. code-tab:: xml

        <shape type="linearcurve">
            <string name="filename" value="strands.txt"/>
            <bsdf type="fakefur_strand">
                <string name="tangents" value="strands_tangents.npy"/>
                <float name="kd" value="0.5"/>
            </bsdf>
        </shape>

    .. code-tab:: python

        'type': 'linearcurve', 'filename': 'strands.txt',
        'bsdf': {'type': 'fakefur_strand', 'tangents': 'strands_tangents.npy', 'kd': 0.5}
"""

from __future__ import annotations

import math
import os
from types import ModuleType
from typing import Any, Sequence

import drjit as dr
import numpy as np

import mitsuba as mi

from . import PluginBase, variant_class
from .fakefur import color_texture, float_texture
from ..model import coat, fibre
from ..model.core import FurParams, HairGeometry, reference_tangent
from ..params import FakeFurError

STRAND_FLOATS = ('kd', 'ks', 'exponent', 'reflect', 'transmit')
NORMALIZATIONS = ('goldman', 'fibre')


class FakeFurStrandBSDF(PluginBase):
    """The methods of the ``fakefur_strand`` BSDF; :func:`make_strand_class` makes them
    a subclass of the active variant's ``mi.BSDF``."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        self.m_textures = {name: color_texture(mi, props, name)
                           for name in ('hair_color', 'specular_color')}
        self.m_textures.update({name: float_texture(mi, props, name)
                                for name in STRAND_FLOATS})
        if 'tangents' not in props:
            raise FakeFurError('fakefur_strand: "tangents" (a .npy file of per-strand '
                               'hair directions) is required')
        # found as Mitsuba finds a plugin's file: beside the scene that names it too
        path = str(mi.file_resolver().resolve(props.get('tangents')))
        if not os.path.isfile(path):
            raise FakeFurError(f'fakefur_strand: tangents file "{path}" does not exist')
        t = np.load(path).astype(np.float32)
        if t.ndim != 2 or t.shape[1] != 3:
            raise FakeFurError(f'fakefur_strand: tangents file "{path}" must hold an '
                               f'(N, 3) array, got shape {t.shape}')
        self.m_normalization = props.get('normalization', 'goldman')
        if self.m_normalization not in NORMALIZATIONS:
            raise FakeFurError('fakefur_strand: "normalization" must be one of '
                               f'{", ".join(NORMALIZATIONS)}, got '
                               f'"{self.m_normalization}"')
        # by the curve's primitive index: fakefur_mi.strands.write gives each strand one
        # segment; the numpy array itself in scalar variants
        self.m_tangents = t if mi.Float is float else mi.Float(t.ravel())
        self.m_count = len(t)
        self.m_components = [self.FLAGS_DIFFUSE, self.FLAGS_GLOSSY]
        self.m_flags = self.FLAGS_DIFFUSE | self.FLAGS_GLOSSY

    @property
    def normalization(self) -> str:
        """The hair's normalisation: ``goldman`` or ``fibre``."""
        return self.m_normalization

    def traverse(self, callback: mi.TraversalCallback) -> None:
        for name, tex in self.m_textures.items():
            callback.put(name, tex, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys: Sequence[str] = ()) -> None:
        pass

    def _tangent(self, si: mi.SurfaceInteraction3f, active: mi.Bool) -> mi.Vector3f:
        """The strand's world-space direction."""
        if mi.Float is float:  # scalar variants: one lane, a Python index
            return mi.Vector3f(*(float(c) for c in self.m_tangents[si.prim_index]))
        return dr.gather(mi.Vector3f, self.m_tangents, si.prim_index, active)

    def _lobes(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
               active: mi.Bool) -> tuple[mi.UnpolarizedSpectrum, mi.UnpolarizedSpectrum]:
        tx = self.m_textures
        t_world = self._tangent(si, active)
        t = reference_tangent(si.to_local(t_world))
        e, l = si.wi, wo
        if ctx.mode == mi.TransportMode.Importance:
            e, l = l, e
        p = FurParams()
        for name in STRAND_FLOATS:
            setattr(p, name, tx[name].eval_1(si, active))
        p.hair_color = tx['hair_color'].eval(si, active)
        p.specular_color = tx['specular_color'].eval(si, active)
        return coat.hair_lobes(p, t, e, l, self.m_normalization == 'fibre')

    def eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
             active: mi.Bool = True) -> mi.UnpolarizedSpectrum:
        diffuse, glossy = self._lobes(ctx, si, wo, active)
        value = dr.zeros(mi.UnpolarizedSpectrum)
        if ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0):
            value += diffuse
        if ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1):
            value += glossy
        return dr.select(active, value, 0.0)

    def _frame(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f,
               active: mi.Bool) -> tuple[mi.Vector3f, mi.Float, mi.Float]:
        """(E, T, p, p_spec) of the fibre: E the camera side in the transport mode."""
        tx = self.m_textures
        t_world = self._tangent(si, active)
        t = reference_tangent(si.to_local(t_world))
        p = tx['exponent'].eval_1(si, active)
        p_spec = fibre.fibre_specular_probability(
            tx['kd'].eval_1(si, active), tx['hair_color'].eval(si, active),
            tx['ks'].eval_1(si, active), tx['specular_color'].eval(si, active))
        return t, p, p_spec

    def pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
            active: mi.Bool = True) -> mi.Float:
        if self.m_normalization != 'fibre':
            return dr.select(active, mi.Float(1.0 / (4.0 * math.pi)), 0.0)
        # the density samples the lobe about si.wi, in either transport mode
        t, p, p_spec = self._frame(ctx, si, active)
        geo = HairGeometry(t, wo, si.wi)
        return dr.select(active, fibre.fibre_pdf(geo, p, p_spec), 0.0)

    def eval_pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                 active: mi.Bool = True) -> tuple[mi.UnpolarizedSpectrum, mi.Float]:
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def sample(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, sample1: mi.Float,
               sample2: mi.Point2f,
               active: mi.Bool = True) -> tuple[mi.BSDFSample3f, mi.UnpolarizedSpectrum]:
        sample1, sample2 = mi.Float(sample1), mi.Point2f(sample2)
        bs = dr.zeros(mi.BSDFSample3f)
        if self.m_normalization == 'fibre':
            t, p, p_spec = self._frame(ctx, si, active)
            bs.wo, glossy = fibre.sample_fibre(si.wi, t, p, p_spec, sample1, sample2)
        else:
            bs.wo = mi.warp.square_to_uniform_sphere(sample2)
            glossy = mi.Bool(False)
        bs.pdf = self.pdf(ctx, si, bs.wo, active)
        active = active & (bs.pdf > 0)  # not in place
        bs.eta = 1.0
        bs.sampled_component = dr.select(glossy, mi.UInt32(1), mi.UInt32(0))
        reflect = bs.wo.z >= 0
        bs.sampled_type = dr.select(
            glossy,
            dr.select(reflect, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                      mi.UInt32(+mi.BSDFFlags.GlossyTransmission)),
            dr.select(reflect, mi.UInt32(+mi.BSDFFlags.DiffuseReflection),
                      mi.UInt32(+mi.BSDFFlags.DiffuseTransmission)))
        value = self.eval(ctx, si, bs.wo, active)
        return bs, dr.select(active, value / dr.select(active, bs.pdf, 1.0), 0.0)

    def to_string(self) -> str:
        return (f'FakeFurStrand[strands = {self.m_count}, '
                f'normalization = {self.m_normalization}, '
                + ', '.join(f'{k} = {v}' for k, v in self.m_textures.items()) + ']')


def make_strand_class(mi: ModuleType) -> type:
    """The ``fakefur_strand`` BSDF class for the active Mitsuba variant."""
    cls: Any = variant_class(mi.BSDF, FakeFurStrandBSDF, 'FakeFurStrand')
    sides = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
    cls.FLAGS_DIFFUSE = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
                         | sides)
    cls.FLAGS_GLOSSY = (mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.GlossyTransmission
                        | sides)
    return cls
