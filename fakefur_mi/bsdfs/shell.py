"""
.. _bsdf-fakefur_shell:

The fur layer past the skin (:monosp:`fakefur_shell`)
-----------------------------------------------------

.. pluginparameters::

 * - coat
   - |bsdf|
   - The skin's ``fakefur`` BSDF: the layer reads its hair parameters (density, hair
     length and radii, tangent, hair colours and lobes) at each point, so that one
     set of textures drives both, and the fit's gradients reach the layer through them.
 * - skin
   - |shape|
   - The skin (the shape the coat is on), for the test whether a ray reaches it.
 * - layer
   - |shape|
   - A copy of the shell's own geometry (this BSDF's shape), for the chord's length.
 * - spread
   - |float| or |texture|
   - S, the ratio of the layer's top area to the skin's under it, by which the hairs
     thin out with height over curved skin ((1 + h/R)^2 over a sphere; a mesh
     attribute over meshes). (Default: 1)

A BSDF for the offset shell that ``fakefur_mi.layer`` grows over a skin whose
``fakefur`` coat says ``shell``: the hair layer of height h = l max(T.N, 0.05)
that Goldman's coverage x(V) = D A_h |V x T| / V.z crosses. At the shell a ray
from outside is followed through the layer (against ``layer`` and ``skin``):

- if it reaches the skin, the shell is exactly transparent (null, weight 1) and
  the skin's ``fakefur`` gives it today's alpha(E): nothing changes inside the
  outline;
- if it passes the skin inside the layer (the outline), it meets a hair with
  probability alpha = 1 - e^(-tau) (or ``hair_count``'s binomial form), tau the
  optical depth of its chord through a fibre medium of extinction
  sigma(w) = D A_h |w x T| / h (Simpson's rule over the chord's ends and middle);
  the hair met is the coat's reference hair as a fibre (MODEL.md's psi, or the
  fibre-normalised hair when the coat has ``multiple_scattering``).

Rays from inside the layer (from the skin, or a hair) pass unchanged: the skin's
BSDF already holds the coat's effect on them. The shell has a null component
(index 0) and the hair's diffuse (1) and glossy (2) ones, as Mitsuba's ``mask``:
``eval`` is alpha psi, ``eval_null_transmission`` 1 - alpha, ``sample`` picks the
hair with probability alpha. Shadow rays need an integrator that takes null
transmission along them: ``volpath`` or ``prbvolpath`` (``fakefur_mi.layer``
switches ``path`` and ``prb`` to them).

Users do not write this plugin: they give the coat one option, and the loaders
(``fakefur_mi.load_file``, ``fakefur_mi.load_dict``, the ``fakefur`` command) grow
the shell.

.. tabs::

    .. code-tab:: xml

        <shape type="sphere">
            <bsdf type="fakefur">
                <float name="length" value="0.08"/>
                <float name="radius_base" value="1e-4"/>
                <float name="radius_tip" value="5e-5"/>
                <float name="density" value="41700"/>
                <boolean name="shell" value="true"/>
            </bsdf>
        </shape>

    .. code-tab:: python

        'ball': {'type': 'sphere', 'bsdf': {
            'type': 'fakefur', 'length': 0.08, 'radius_base': 1e-4,
            'radius_tip': 5e-5, 'density': 41700.0, 'shell': True}}
"""

import drjit as dr

from .. import model
from ..params import FakeFurError


def _not(mask):
    """~mask for Dr.Jit masks, not mask for the Python bools of scalar variants."""
    return (not mask) if isinstance(mask, bool) else ~mask


def make_shell_class(mi):
    """Build the ``fakefur_shell`` BSDF class for the active Mitsuba variant."""

    class FakeFurShell(mi.BSDF):
        SIDES = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
        FLAGS_NULL = mi.BSDFFlags.Null | SIDES
        FLAGS_DIFFUSE = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
                         | SIDES)
        FLAGS_GLOSSY = (mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.GlossyTransmission
                        | SIDES)

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            for name in ('coat', 'skin', 'layer'):
                if name not in props:
                    raise FakeFurError(f'fakefur_shell: "{name}" is required (the shell is '
                                       'grown by fakefur_mi.layer from a coat with "shell")')
            coat = props.get('coat')
            if not hasattr(coat, 'fur_params'):
                raise FakeFurError('fakefur_shell: "coat" must be a fakefur BSDF, got '
                                   f'{type(coat).__name__}')
            if 'length' not in coat.m_textures:
                raise FakeFurError('fakefur_shell: the layer needs the hair length: give the '
                                   'coat "length", "radius_base" and "radius_tip" instead '
                                   'of "hair_area"')
            self.m_coat = coat
            skin = props.get('skin')
            layer = props.get('layer')
            # under their own ids: Mitsuba renames a loaded object to its key
            self.m_inner = mi.load_dict({'type': 'scene', skin.id() or 'skin': skin,
                                         layer.id() or 'layer': layer})
            self.m_skin_ptr = skin if mi.Float is float else mi.ShapePtr(skin)
            self.m_fibre = bool(coat.m_multiple_scattering)
            # S, the layer's top area over the skin's (a mesh attribute on mesh shells)
            self.m_spread = props.get_texture('spread', 1.0)
            # null, the hair met in the layer (diffuse, glossy), the skin's coat (its two)
            self.m_components = [self.FLAGS_NULL, self.FLAGS_DIFFUSE, self.FLAGS_GLOSSY,
                                 coat.m_components[0], coat.m_components[1]]
            self.m_flags = (self.FLAGS_NULL | self.FLAGS_DIFFUSE | self.FLAGS_GLOSSY
                            | coat.m_flags)

        def traverse(self, callback):
            pass  # the coat's textures are the parameters, traversed with the skin

        def parameters_changed(self, keys=[]):
            pass

        # -- the layer -----------------------------------------------------

        def _chord(self, si, active):
            """Follow the ray that arrives at si from outside through the layer.

            Returns (skin, on_skin, alpha, p): the interaction where it reaches the
            skin, the lanes that do, and for the others the probability alpha of
            meeting a hair on the chord, with the coat's parameters p at si."""
            d = si.to_world(-si.wi)
            entering = active & (dr.dot(si.n, d) < 0.0)
            # from si along d itself (spawn_ray's offset along the normal would move the
            # line, and a grazing ray's point on the skin with it)
            ray = mi.Ray3f(si.p + d * self.step(si), d)
            # one trace against the skin and the layer's own copy: the first hit is the
            # skin or the layer's far side, where the chord ends
            hit = self.m_inner.ray_intersect(ray, entering)
            on_skin = entering & hit.is_valid() & (hit.shape == self.m_skin_ptr)
            graze = entering & hit.is_valid() & _not(on_skin)
            p = self.m_coat.fur_params(si, graze)
            alpha = self._layer_opacity(si, hit, d, p, graze)
            return hit, on_skin, alpha, p

        def _layer_opacity(self, si, out, d, p, graze):
            """alpha of the chord from si along d to ``out``, where it leaves the layer."""
            q = self.m_coat.layer_params(out, graze)

            def end(si_, params):
                return model.LayerEnd(
                    t=si_.to_world(params.tangent), n=si_.sh_frame.n,
                    density=params.density, hair_area=params.hair_area,
                    length=params.length, radius_base=params.radius_base,
                    radius_tip=params.radius_tip, spread=self.m_spread.eval_1(si_, graze))

            tau = model.layer_depth(d, end(si, p), end(out, q), out.t + self.step(si))
            alpha = model.opacity(dr.select(graze, tau, 0.0), p.hair_count)
            return dr.select(graze, alpha, 0.0)

        @staticmethod
        def step(si):
            """How far along the ray the chord's trace starts, past the shell itself."""
            return (1.0 + dr.max(dr.abs(si.p))) * 1e-4

        def _coat_ctx(self, ctx):
            """The context for the coat: its components are the shell's 3 and 4."""
            if ctx.component == 0xFFFFFFFF:
                return ctx
            c = mi.BSDFContext(ctx.mode, ctx.type_mask, 0)
            c.component = ctx.component - 3 if ctx.component >= 3 else 0xFFFFFFFE
            return c

        def _lobes(self, ctx, si, p, wo, active):
            e, l = si.wi, wo
            if ctx.mode == mi.TransportMode.Importance:
                e, l = l, e
            diffuse, glossy = model.hair_lobes(p, p.tangent, e, l, self.m_fibre)
            # darkened where the skin turns from L, as the coat's reference hair is
            shade = model.layer_hair_shade(l, p)
            return diffuse * shade, glossy * shade

        def _hair_pdf(self, si, p, wo):
            if not self.m_fibre:
                return mi.Float(0.25 * model.INV_PI)
            with dr.suspend_grad():
                geo = model.HairGeometry(p.tangent, wo, si.wi)
                return model.fibre_pdf(geo, p.exponent, self._p_spec(p))

        def _p_spec(self, p):
            return model.fibre_specular_probability(p.kd, p.hair_color, p.ks,
                                                    p.specular_color)

        def _enabled(self, ctx):
            return (ctx.is_enabled(mi.BSDFFlags.Null, 0),
                    ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1),
                    ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 2))

        def _hair_value(self, ctx, si, p, wo, enabled, active):
            diffuse, glossy = self._lobes(ctx, si, p, wo, active)
            value = dr.zeros(mi.UnpolarizedSpectrum)
            if enabled[1]:
                value += diffuse
            if enabled[2]:
                value += glossy
            return value

        @staticmethod
        def _to_skin(si, skin, w):
            return skin.to_local(si.to_world(w))

        # -- BSDF interface --------------------------------------------------

        def eval(self, ctx, si, wo, active=True):
            wo = mi.Vector3f(wo)
            return self._eval(ctx, si, wo, self._chord(si, active), active)

        def pdf(self, ctx, si, wo, active=True):
            wo = mi.Vector3f(wo)
            return self._pdf(ctx, si, wo, self._chord(si, active), active)

        def eval_pdf(self, ctx, si, wo, active=True):
            wo = mi.Vector3f(wo)
            chord = self._chord(si, active)  # once for both
            return (self._eval(ctx, si, wo, chord, active),
                    self._pdf(ctx, si, wo, chord, active))

        def _eval(self, ctx, si, wo, chord, active):
            enabled = self._enabled(ctx)
            skin, on_skin, alpha, p = chord
            value = self.m_coat.eval(self._coat_ctx(ctx), skin, self._to_skin(si, skin, wo),
                                     on_skin)
            value = dr.select(on_skin, value, 0.0)
            if enabled[1] or enabled[2]:
                hair = alpha * self._hair_value(ctx, si, p, wo, enabled, active)
                value = dr.select(alpha > 0.0, hair, value)
            if enabled[0]:
                # exactly the null event's direction (no light or hair sample is): its
                # weight 1 - alpha, so that path-replay integrators (prb, prbvolpath),
                # which differentiate a sampled event through eval, get its gradient
                null = (_not(on_skin) & (wo.x == -si.wi.x) & (wo.y == -si.wi.y)
                        & (wo.z == -si.wi.z))
                value = dr.select(null, 1.0 - alpha, value)
            return dr.select(active, value, 0.0)

        def _pdf(self, ctx, si, wo, chord, active):
            enabled = self._enabled(ctx)
            skin, on_skin, alpha, p = chord
            pdf = dr.select(on_skin, self.m_coat.pdf(self._coat_ctx(ctx), skin,
                                                     self._to_skin(si, skin, wo), on_skin), 0.0)
            if enabled[1] or enabled[2]:
                hair = self._hair_pdf(si, p, wo)
                if enabled[0]:
                    hair *= dr.detach(alpha)
                pdf = dr.select(alpha > 0.0, hair, pdf)
            return dr.select(active, pdf, 0.0)

        def eval_null_transmission(self, si, active=True):
            _, on_skin, alpha, _ = self._chord(si, active)
            return mi.UnpolarizedSpectrum(dr.select(active & _not(on_skin), 1.0 - alpha, 0.0))

        def sample(self, ctx, si, sample1, sample2, active=True):
            sample1, sample2 = mi.Float(sample1), mi.Point2f(sample2)
            enabled = self._enabled(ctx)
            hair_on = enabled[1] or enabled[2]
            skin, on_skin, alpha, p = self._chord(si, active)
            if not enabled[0]:
                alpha = dr.select(alpha > 0.0, 1.0, 0.0)
            if not hair_on:
                alpha = mi.Float(0.0)
            a = dr.detach(alpha)
            bs = dr.zeros(mi.BSDFSample3f)
            # the null event, as Mitsuba's mask: weight 1 (its gradient that of 1 - alpha)
            bs.wo = -si.wi
            bs.eta = 1.0
            bs.pdf = 1.0 - a
            bs.sampled_component = mi.UInt32(0)
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.Null)
            weight = mi.UnpolarizedSpectrum(1.0)
            if dr.grad_enabled(alpha):
                weight = dr.replace_grad(weight, mi.UnpolarizedSpectrum(
                    (1.0 - alpha) / dr.maximum(1.0 - a, 1e-12)))
            if not enabled[0]:
                weight = mi.UnpolarizedSpectrum(0.0)
            # the hair met on the chord
            hair = active & (a > 0.0) & (sample1 < a)
            u = dr.select(hair, sample1 / dr.select(hair, a, 1.0), 0.0)
            if self.m_fibre:
                wo, glossy = model.sample_fibre(si.wi, p.tangent, p.exponent,
                                                self._p_spec(p), u, sample2)
            else:
                wo = mi.warp.square_to_uniform_sphere(sample2)
                glossy = mi.Bool(False)
            pdf = self._hair_pdf(si, p, wo)
            hair &= pdf > 0.0
            value = self._hair_value(ctx, si, p, wo, enabled, hair)
            hair_weight = value / dr.select(hair, pdf, 1.0) * (alpha / dr.select(hair, a, 1.0))
            reflect = wo.z >= 0.0
            kind = dr.select(
                glossy,
                dr.select(reflect, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                          mi.UInt32(+mi.BSDFFlags.GlossyTransmission)),
                dr.select(reflect, mi.UInt32(+mi.BSDFFlags.DiffuseReflection),
                          mi.UInt32(+mi.BSDFFlags.DiffuseTransmission)))
            bs.wo = dr.select(hair, wo, bs.wo)
            bs.pdf = dr.select(hair, a * pdf, bs.pdf)
            bs.sampled_component = dr.select(hair, dr.select(glossy, mi.UInt32(2),
                                                             mi.UInt32(1)), mi.UInt32(0))
            bs.sampled_type = dr.select(hair, kind, bs.sampled_type)
            weight = dr.select(hair, hair_weight, weight)
            # the skin, where the ray reaches it: the coat there, as if it were here
            cs, cw = self.m_coat.sample(self._coat_ctx(ctx), skin, sample1, sample2, on_skin)
            bs.wo = dr.select(on_skin, si.to_local(skin.to_world(cs.wo)), bs.wo)
            bs.pdf = dr.select(on_skin, cs.pdf, bs.pdf)
            bs.sampled_component = dr.select(on_skin, cs.sampled_component + 3,
                                             bs.sampled_component)
            bs.sampled_type = dr.select(on_skin, cs.sampled_type, bs.sampled_type)
            weight = dr.select(on_skin, cw, weight)
            ok = active & (bs.pdf > 0.0)
            return bs, dr.select(ok, weight, 0.0)

        def to_string(self):
            return (f'FakeFurShell[fibre = {self.m_fibre}, '
                    f'coat = {type(self.m_coat).__name__}]')

    return FakeFurShell
