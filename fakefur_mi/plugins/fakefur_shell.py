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

A BSDF for the offset shell that ``fakefur_mi.shells`` grows over a skin whose
``fakefur`` coat says ``shell``: the hair layer of height h = l max(T.N, 0.05)
that Goldman's coverage x(V) = D A_h |V x T| / V.z crosses. At the shell a ray
from outside is followed through the layer (against ``layer`` and ``skin``):

- if it reaches the skin, the shell is exactly transparent (null, weight 1) and
  the skin's ``fakefur`` gives it today's alpha(E): nothing changes inside the
  outline;
- if it passes the skin inside the layer (the outline), it meets a hair with
  probability alpha = 1 - e^(-tau) (or ``hair_count``'s binomial form), tau the
  optical depth of its chord through a fibre medium of extinction
  sigma(w) = D A_h |w x T| / h (Gauss-Legendre along the chord); the hair met is
  the coat's reference hair as a fibre (MODEL.md's psi, or the fibre-normalised hair
  when the coat has ``multiple_scattering``), taken where the chord meets it (its
  direction and height at each node, with the probability that the first hair is
  there) and under the layer's own shadow along L from there (docs/MODEL.md, "The
  hair met"); with ``multiple_scattering``, the light that this single scattering
  loses to the layer and the skin comes back as the coat's does (model.layer.layer_lost).

Rays from inside the layer (from the skin, or a hair) pass unchanged: the skin's
BSDF already holds the coat's effect on them. The shell has a null component
(index 0) and the hair's diffuse (1) and glossy (2) ones, as Mitsuba's ``mask``:
``eval`` is alpha psi, ``eval_null_transmission`` 1 - alpha, ``sample`` picks the
hair with probability alpha. Shadow rays need an integrator that takes null
transmission along them: ``volpath`` or ``prbvolpath`` (``fakefur_mi.shells``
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

from __future__ import annotations

import dataclasses
import weakref
from typing import Any, Callable, NamedTuple, Sequence
from types import ModuleType

import drjit as dr
import numpy as np

import mitsuba as mi

from . import PluginBase, variant_class
from ..mesh import NO_FACE, face_neighbours, mesh_arrays
from ..model import coat as coat_model, curved, fibre, layer, multiple
from ..model.core import FurParams, HairGeometry, INV_PI, opacity
from ..params import FakeFurError, is_coat

WALK = 8  # the skin's faces a ray's walk visits, from the one under the shell's
STEEP = 0.3  # |cos| to the shell's normal above which a hit past the first face is taken


def _not(mask: mi.Bool) -> mi.Bool:
    """~mask for Dr.Jit masks, not mask for the Python bools of scalar variants."""
    return (not mask) if isinstance(mask, bool) else ~mask


def _width(si: mi.SurfaceInteraction3f) -> int:
    """The number of lanes of si (1 in scalar variants, where dr.width would refuse)."""
    return 1 if isinstance(si.t, float) else dr.width(si.t)


class Chord(NamedTuple):
    """A ray that arrives at the shell from outside, followed through the layer."""
    end: Any       # the interaction where it ends: on the skin, or where it leaves
    on_skin: Any   # the lanes that reach the skin
    graze: Any     # the lanes that pass it inside the layer (the outline)
    d: Any         # the ray's direction (world)


class HairSample(NamedTuple):
    """What the outline's part of ``sample`` returns (the same fields off it)."""
    alpha: Any        # the chord's opacity (detached), 0 off the outline
    null_weight: Any  # the null event's weight, 1, with the gradient of 1 - alpha
    hair: Any         # the lanes that met a hair
    wo: Any           # the hair's sampled direction
    glossy: Any       # whether it was the highlight's
    pdf: Any          # its density, given that a hair was met
    weight: Any       # eval / pdf of the hair, times alpha / a



class FakeFurShellBSDF(PluginBase):
    """The methods of the ``fakefur_shell`` BSDF; :func:`make_shell_class` makes them a
    subclass of the active variant's ``mi.BSDF``."""

    def __init__(self, props: mi.Properties) -> None:
        mi.BSDF.__init__(self, props)
        for name in ('coat', 'skin', 'layer'):
            if name not in props:
                raise FakeFurError(f'fakefur_shell: "{name}" is required (the shell is '
                                   'grown by the loaders from a coat with "shell")')
        coat = props.get('coat')
        if not is_coat(coat):
            raise FakeFurError('fakefur_shell: "coat" must be a fakefur BSDF, got '
                               f'{type(coat).__name__}')
        if not coat.has_hair_geometry:
            raise FakeFurError('fakefur_shell: the layer needs the hair length: give the '
                               'coat "length", "radius_base" and "radius_tip" instead '
                               'of "hair_area"')
        self.m_coat = coat
        self._load_skin(props.get('skin'), props.get('layer'))
        self.m_fibre = bool(coat.multiple_scattering)
        # S, the layer's top area over the skin's (a mesh attribute on mesh shells)
        self.m_spread = props.get_texture('spread', 1.0)
        # null, the hair met in the layer (diffuse, glossy), the skin's coat (its two)
        self.m_components = [self.FLAGS_NULL, self.FLAGS_DIFFUSE, self.FLAGS_GLOSSY,
                             coat.flags(0), coat.flags(1)]
        self.m_flags = self.FLAGS_NULL | self.FLAGS_DIFFUSE | self.FLAGS_GLOSSY | coat.flags()

    def _load_skin(self, skin: mi.Shape, layer: mi.Shape) -> None:
        """The scene of the skin and the layer's copy that chords are traced in, and
        the skin mesh's faces for the walk."""
        # under their own ids: Mitsuba renames a loaded object to its key
        self.m_inner = mi.load_dict({'type': 'scene', skin.id() or 'skin': skin,
                                     layer.id() or 'layer': layer})
        self.m_skin_ptr = skin if mi.Float is float else mi.ShapePtr(skin)
        self.m_skin = skin
        # the shell over a mesh has the skin's faces, in their order (fakefur_mi/shells.py): the
        # walk from the face under the shell's face across its neighbours
        self.m_skin_mesh = skin.is_mesh()
        self.m_walk = self.m_skin_mesh and mi.Float is not float
        if self.m_walk:
            v, f, _ = mesh_arrays(mi, skin)
            self.m_faces = mi.UInt32(f.astype(np.uint32).ravel())
            self.m_positions = mi.Float(v.astype(np.float32).ravel())
            self.m_neighbours = mi.UInt32(face_neighbours(f).ravel())

    @property
    def coat(self) -> mi.BSDF:
        """The skin's ``fakefur`` coat, whose parameters the layer reads."""
        return self.m_coat

    @property
    def skin(self) -> mi.Shape:
        """The skin shape under the layer."""
        return self.m_skin

    @property
    def inner_scene(self) -> mi.Scene:
        """The scene of the skin and the layer's copy, where chords are traced."""
        return self.m_inner

    def traverse(self, callback: mi.TraversalCallback) -> None:
        pass  # the coat's textures are the parameters, traversed with the skin

    def parameters_changed(self, keys: Sequence[str] = ()) -> None:
        pass

    # -- the layer -----------------------------------------------------

    def _chord(self, si: mi.SurfaceInteraction3f, active: mi.Bool) -> Chord:
        """Follow the ray that arrives at si from outside through the layer.

        Returns a Chord."""
        ray = self.follow(si)
        d = ray.d
        entering = active & (dr.dot(si.n, d) < 0.0)
        # first the skin's own primitive under the shell's (the face with the
        # shell's index, on a mesh; a sphere's or cylinder's one): most rays reach
        # the skin there, with no trace
        if self.m_walk:
            pi = self._walk(ray, si.prim_index, entering,
                            dr.dot(si.n, d) < -STEEP)
        elif self.m_skin_mesh:
            pi = self.m_skin.ray_intersect_triangle(si.prim_index, ray, entering)
        else:
            pi = self.m_skin.ray_intersect_preliminary(ray, 0, entering)
        far = entering & _not(pi.is_valid())
        # the others, one trace against the skin and the layer's own copy: the
        # first hit is the skin or the layer's far side, where the chord ends (a
        # branch: only packets with such a lane trace)
        if isinstance(far, bool):  # scalar variants
            if far:
                pi = self.m_inner.ray_intersect_preliminary(ray, active=far)
        else:
            shell: Callable[[], Any] = weakref.ref(self)  # no reference from the branch
            pi = dr.if_stmt((), far, lambda: shell().m_inner.ray_intersect_preliminary(
                ray, active=far), lambda: pi)
        hit = pi.compute_surface_interaction(ray, mi.RayFlags.All,
                                             entering & pi.is_valid())
        on_skin = entering & hit.is_valid() & (hit.shape == self.m_skin_ptr)
        graze = entering & hit.is_valid() & _not(on_skin)
        return Chord(hit, on_skin, graze, d)

    def _walk(self, ray: mi.Ray3f, face: mi.UInt32, active: mi.Bool,
              steep: mi.Bool) -> mi.PreliminaryIntersection3f:
        """The ray's hit on the skin mesh found by a walk over its faces: from
        ``face`` (the one under the shell's), each step intersects the face's plane
        and, where the point is outside it, crosses the edge it lies beyond, WALK
        faces at most. Only a hit inside a face is taken (the walk's own test is the
        ray-triangle test), past the first face only on ``steep`` lanes: a shallow
        ray can leave the layer in a crease and meet the skin again beyond it, or
        skim a bump; a ray that ends the walk without a hit is traced. A symbolic
        loop: a packet of lanes stops at its last lane's hit (or dead end), so
        that the walk's length costs only the rays that need it."""
        n = dr.width(ray.o)
        found = dr.zeros(mi.Bool, n)
        hit_t = dr.full(mi.Float, dr.inf, n)
        hit_uv = dr.zeros(mi.Point2f, n)
        face = mi.UInt32(face)
        alive = mi.Bool(active)
        step = dr.zeros(mi.UInt32, n)
        # the body refers to the arrays, not to the shell (_outline)
        faces, positions, neighbours = self.m_faces, self.m_positions, self.m_neighbours

        def body(face: mi.UInt32, alive: mi.Bool, found: mi.Bool, hit_t: mi.Float,
                 hit_uv: mi.Point2f, step: mi.UInt32) -> tuple[Any, ...]:
            idx = dr.gather(mi.Vector3u, faces, face, alive)
            p0 = dr.gather(mi.Point3f, positions, idx.x, alive)
            e1 = dr.gather(mi.Point3f, positions, idx.y, alive) - p0
            e2 = dr.gather(mi.Point3f, positions, idx.z, alive) - p0
            pv = dr.cross(ray.d, e2)
            det = dr.dot(e1, pv)
            flat = det == 0.0
            inv = dr.rcp(dr.select(flat, 1.0, det))
            tv = ray.o - p0
            u = dr.dot(tv, pv) * inv
            qv = dr.cross(tv, e1)
            v = dr.dot(ray.d, qv) * inv
            t = dr.dot(e2, qv) * inv
            w = 1.0 - u - v
            inside = (alive & ~flat & (u >= 0.0) & (v >= 0.0) & (w >= 0.0) & (t > 0.0)
                      & (t < ray.maxt))
            found |= inside
            hit_t = dr.select(inside, t, hit_t)
            hit_uv = dr.select(inside, mi.Point2f(u, v), hit_uv)
            # across the edge opposite the corner of the least barycentric
            corner = dr.select((w <= u) & (w <= v), mi.UInt32(0),
                               dr.select(u <= v, mi.UInt32(1), mi.UInt32(2)))
            alive &= ~inside & ~flat & steep
            nxt = dr.gather(mi.UInt32, neighbours, face * 3 + corner, alive)
            alive &= nxt != NO_FACE
            face = dr.select(alive, nxt, face)
            step += 1
            alive &= step < WALK
            return face, alive, found, hit_t, hit_uv, step

        face, alive, found, hit_t, hit_uv, step = dr.while_loop(
            (face, alive, found, hit_t, hit_uv, step), lambda *state: state[1], body,
            labels=('face', 'alive', 'found', 'hit_t', 'hit_uv', 'step'),
            label='fakefur_shell walk')
        pi = dr.zeros(mi.PreliminaryIntersection3f, n)
        pi.valid = found
        pi.t = hit_t
        pi.prim_uv = hit_uv
        pi.prim_index = face  # a lane's face stays where it found its hit
        pi.shape = dr.select(found, self.m_skin_ptr, dr.zeros(mi.ShapePtr, n))
        return pi

    def _outline(self, si: mi.SurfaceInteraction3f, chord: Chord,
                 fn: Callable[[Any, FurParams, mi.Float], tuple[Any, ...]],
                 otherwise: tuple[Any, ...]) -> tuple[Any, ...]:
        """fn(shell, p, alpha) on the lanes of ``chord`` that pass the skin inside the
        layer (shell this BSDF, p the coat's parameters at si, alpha the chord's
        opacity), the tuple ``otherwise`` on the others. A symbolic conditional: the
        JIT compiles it as a branch, so that the outline's work (the coat's textures,
        the chord's quadrature, the hair) is done only where some lane of a packet is
        at the outline. ``otherwise`` is made before the branch, and fn returns no
        value made from constants alone inside it (take those from ``otherwise``: the
        LLVM backend would define such a constant in the branch and use it after).

        Neither the branch nor fn holds a reference to the shell (fn takes it as an
        argument, and does not name ``self``): under AD, Dr.Jit keeps a
        differentiable conditional's functions in the graph, which the coat's
        parameters keep alive, so a branch that held the shell would keep the shell,
        its coat and their textures alive for good after a gradient (and Dr.Jit would
        trace them into every later call on BSDFs)."""
        hit, graze, d = chord.end, chord.graze, chord.d
        shell: Callable[[], Any] = weakref.ref(self)

        def outline() -> tuple[Any, ...]:
            this = shell()
            p = this.m_coat.fur_params(si, graze)
            alpha, hairs = this._layer_opacity(si, hit, d, p, graze)
            # where the ray meets its hair, in si's frame, for the hair's lobes
            p.layer_hairs = [(w, dataclasses.replace(h, n=si.to_local(h.n), t=si.to_local(h.t),
                                                     t_e=si.to_local(h.t_e)))
                             for w, h in hairs]
            return fn(this, p, alpha)

        if isinstance(graze, bool):  # scalar variants: a Python branch
            return outline() if graze else otherwise
        return dr.if_stmt((), graze, outline, lambda: otherwise)

    def _layer_opacity(self, si: mi.SurfaceInteraction3f, out: mi.SurfaceInteraction3f,
                       d: mi.Vector3f, p: FurParams, graze: mi.Bool
                       ) -> tuple[mi.Float, list[tuple[mi.Float, layer.LayerEnd]]]:
        """(alpha, hairs) of the chord from si along d to ``out``, where it leaves
        the layer: its opacity, and where it meets its hair (model.layer.layer_chord)."""
        q = self.m_coat.layer_params(out, graze)
        tau, hairs = layer.layer_chord(d, self._end(si, p, graze),
                                       self._end(out, q, graze), out.t + self.step(si))
        alpha = opacity(dr.select(graze, tau, 0.0), p.hair_count)
        return dr.select(graze, alpha, 0.0), hairs

    def _end(self, si: mi.SurfaceInteraction3f, p: FurParams, active: mi.Bool) -> layer.LayerEnd:
        """The layer at si (its parameters ``p``) as a LayerEnd, in world space."""
        return layer.LayerEnd(
            t=si.to_world(p.tangent), n=si.sh_frame.n, density=p.density,
            hair_area=p.hair_area, length=p.length, radius_base=p.radius_base,
            radius_tip=p.radius_tip,
            spread=self.m_spread.eval_1(si, active), kappa_t=curved.hair_curvature(p),
            divergence=p.divergence)

    def follow(self, si: mi.SurfaceInteraction3f) -> mi.Ray3f:
        """The ray that arrives at si, followed on past the shell: from si along its
        own direction (spawn_ray's offset along the normal would move the line, and
        a grazing ray's point on the skin with it). It keeps the interaction's time
        and wavelengths: the hit past the shell takes them from the ray, and the coat's
        textures there are evaluated at them (spectral variants)."""
        d = si.to_world(-si.wi)
        return mi.Ray3f(si.p + d * self.step(si), d, si.time, si.wavelengths)

    @staticmethod
    def step(si: mi.SurfaceInteraction3f) -> mi.Float:
        """How far along the ray the chord's trace starts, past the shell itself."""
        return (1.0 + dr.max(dr.abs(si.p))) * 1e-4

    def _coat_ctx(self, ctx: mi.BSDFContext) -> mi.BSDFContext:
        """The context for the coat: its components are the shell's 3 and 4."""
        if ctx.component == 0xFFFFFFFF:
            return ctx
        c = mi.BSDFContext(ctx.mode, ctx.type_mask, 0)
        c.component = ctx.component - 3 if ctx.component >= 3 else 0xFFFFFFFE
        return c

    def _lobes(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, p: FurParams,
               wo: mi.Vector3f,
               active: mi.Bool) -> tuple[mi.UnpolarizedSpectrum, mi.UnpolarizedSpectrum]:
        e, l = si.wi, wo
        if ctx.mode == mi.TransportMode.Importance:
            e, l = l, e
        kappa_l = 0.0  # the skin's normal curvature along L, for the shadow
        curvature = p.curvature
        if curvature is not None:
            kappa_l = dr.maximum(curved.normal_curvature(l, curvature), 0.0)
        diffuse = glossy = 0.0
        # the hair the ray meets, over where it meets it on the chord: its direction
        # there, and the layer's own shadow on it along L
        assert p.layer_hairs is not None  # the outline's (_outline)
        for w, hair in p.layer_hairs:
            d, g = coat_model.hair_lobes(p, hair.t_e, e, l, self.m_fibre)
            shade = w * layer.layer_shadow(l, hair, kappa_l, p.hair_count)
            diffuse, glossy = diffuse + d * shade, glossy + g * shade
        if self.m_fibre:
            # the light that single scattering loses (the layer's shadow on the hair,
            # the skin under it), back as multiply scattered light, as the coat's:
            # lost C_ms L.z / pi about the layer's normal, C_ms the colour of what a
            # hair's single scattering loses
            c_ms = multiple.hair_loss_colour(e, p)
            lost = layer.layer_lost(p.tangent, p.layer_hairs, p.hair_count, curvature)
            diffuse = diffuse + c_ms * lost * (dr.maximum(l.z, 0.0) * INV_PI)
        return diffuse, glossy

    def _hair_pdf(self, si: mi.SurfaceInteraction3f, p: FurParams, wo: mi.Vector3f,
                  uniform: mi.Float) -> mi.Float:
        """The hair's sampling density; ``uniform`` (made outside the outline's
        branch) where it samples the sphere uniformly."""
        if not self.m_fibre:
            return uniform
        with dr.suspend_grad():
            geo = HairGeometry(p.tangent, wo, si.wi)
            return fibre.fibre_pdf(geo, p.exponent, self._p_spec(p))

    def _p_spec(self, p: FurParams) -> mi.Float:
        return fibre.fibre_specular_probability(p.kd, p.hair_color, p.ks,
                                                p.specular_color)

    def _enabled(self, ctx: mi.BSDFContext) -> tuple[bool, bool, bool]:
        return (ctx.is_enabled(mi.BSDFFlags.Null, 0),
                ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1),
                ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 2))

    def _hair_value(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, p: FurParams,
                    wo: mi.Vector3f, enabled: tuple[bool, bool, bool],
                    active: mi.Bool) -> mi.UnpolarizedSpectrum:
        diffuse, glossy = self._lobes(ctx, si, p, wo, active)
        value = dr.zeros(mi.UnpolarizedSpectrum)
        if enabled[1]:
            value += diffuse
        if enabled[2]:
            value += glossy
        return value

    @staticmethod
    def _to_skin(si: mi.SurfaceInteraction3f, skin: mi.SurfaceInteraction3f,
                 w: mi.Vector3f) -> mi.Vector3f:
        return skin.to_local(si.to_world(w))

    # -- BSDF interface --------------------------------------------------

    def eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
             active: mi.Bool = True) -> mi.UnpolarizedSpectrum:
        wo = mi.Vector3f(wo)
        return self._eval(ctx, si, wo, self._chord(si, active), active)

    def pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
            active: mi.Bool = True) -> mi.Float:
        wo = mi.Vector3f(wo)
        return self._pdf(ctx, si, wo, self._chord(si, active), active)

    def eval_pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                 active: mi.Bool = True) -> tuple[mi.UnpolarizedSpectrum, mi.Float]:
        wo = mi.Vector3f(wo)
        chord = self._chord(si, active)  # once for both
        return (self._eval(ctx, si, wo, chord, active),
                self._pdf(ctx, si, wo, chord, active))

    def _eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
              chord: Chord, active: mi.Bool) -> mi.UnpolarizedSpectrum:
        enabled = self._enabled(ctx)
        skin, on_skin = chord.end, chord.on_skin
        value = self.m_coat.eval(self._coat_ctx(ctx), skin, self._to_skin(si, skin, wo),
                                 on_skin)
        value = dr.select(on_skin, value, 0.0)
        hair_on = enabled[1] or enabled[2]

        no_hair = dr.zeros(mi.UnpolarizedSpectrum, _width(si))

        def outline(shell: Any, p: FurParams, alpha: mi.Float) -> tuple[Any, ...]:
            hair = no_hair
            if hair_on:
                # the spectrum's own type: Float times a Spectrum is Dr.Jit's plain array,
                # which the branch's other side (a Spectrum) must match
                hair = mi.UnpolarizedSpectrum(
                    alpha * shell._hair_value(ctx, si, p, wo, enabled, active))
            return alpha, hair

        alpha, hair = self._outline(si, chord, outline, (dr.zeros(mi.Float, _width(si)),
                                                         no_hair))
        if hair_on:
            value = dr.select(alpha > 0.0, hair, value)
        if enabled[0]:
            # exactly the null event's direction (no light or hair sample is): its
            # weight 1 - alpha, so that path-replay integrators (prb, prbvolpath),
            # which differentiate a sampled event through eval, get its gradient
            null = (_not(on_skin) & (wo.x == -si.wi.x) & (wo.y == -si.wi.y)
                    & (wo.z == -si.wi.z))
            value = dr.select(null, 1.0 - alpha, value)
        return dr.select(active, value, 0.0)

    def _pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
             chord: Chord, active: mi.Bool) -> mi.Float:
        enabled = self._enabled(ctx)
        skin, on_skin = chord.end, chord.on_skin
        pdf = dr.select(on_skin, self.m_coat.pdf(self._coat_ctx(ctx), skin,
                                                 self._to_skin(si, skin, wo), on_skin), 0.0)
        if enabled[1] or enabled[2]:
            zero = dr.zeros(mi.Float, _width(si))
            uniform = zero + 0.25 * INV_PI

            def outline(shell: Any, p: FurParams, alpha: mi.Float) -> tuple[Any, ...]:
                hair = shell._hair_pdf(si, p, wo, uniform)
                if enabled[0]:
                    hair *= dr.detach(alpha)
                return alpha, hair

            alpha, hair = self._outline(si, chord, outline, (zero, zero))
            pdf = dr.select(alpha > 0.0, hair, pdf)
        return dr.select(active, pdf, 0.0)

    def eval_null_transmission(self, si: mi.SurfaceInteraction3f,
                               active: mi.Bool = True) -> mi.UnpolarizedSpectrum:
        chord = self._chord(si, active)
        alpha, = self._outline(si, chord, lambda shell, p, alpha: (alpha,),
                               (dr.zeros(mi.Float, _width(si)),))
        return mi.UnpolarizedSpectrum(dr.select(active & _not(chord.on_skin), 1.0 - alpha,
                                                0.0))

    def sample(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, sample1: mi.Float,
               sample2: mi.Point2f,
               active: mi.Bool = True) -> tuple[mi.BSDFSample3f, mi.UnpolarizedSpectrum]:
        sample1, sample2 = mi.Float(sample1), mi.Point2f(sample2)
        enabled = self._enabled(ctx)
        chord = self._chord(si, active)
        skin, on_skin = chord.end, chord.on_skin
        met = self._sample_hair(ctx, si, sample1, sample2, chord, enabled, active)
        bs = dr.zeros(mi.BSDFSample3f)
        # the null event, as Mitsuba's mask: weight 1 (its gradient that of 1 - alpha)
        bs.wo = -si.wi
        bs.eta = 1.0
        bs.pdf = 1.0 - met.alpha
        bs.sampled_component = mi.UInt32(0)
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.Null)
        weight = mi.UnpolarizedSpectrum(met.null_weight)
        if not enabled[0]:
            weight = mi.UnpolarizedSpectrum(0.0)
        # the hair met on the chord
        hair = met.hair
        reflect = met.wo.z >= 0.0
        kind = dr.select(
            met.glossy,
            dr.select(reflect, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                      mi.UInt32(+mi.BSDFFlags.GlossyTransmission)),
            dr.select(reflect, mi.UInt32(+mi.BSDFFlags.DiffuseReflection),
                      mi.UInt32(+mi.BSDFFlags.DiffuseTransmission)))
        bs.wo = dr.select(hair, met.wo, bs.wo)
        bs.pdf = dr.select(hair, met.alpha * met.pdf, bs.pdf)
        bs.sampled_component = dr.select(hair, dr.select(met.glossy, mi.UInt32(2),
                                                         mi.UInt32(1)), mi.UInt32(0))
        bs.sampled_type = dr.select(hair, kind, bs.sampled_type)
        weight = dr.select(hair, met.weight, weight)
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

    def _sample_hair(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f,
                     sample1: mi.Float, sample2: mi.Point2f, chord: Chord,
                     enabled: tuple[bool, bool, bool], active: mi.Bool) -> HairSample:
        """The outline's part of ``sample``: a HairSample, the chord's opacity and the
        hair it meets, drawn with probability alpha (none off the outline)."""
        hair_on = enabled[1] or enabled[2]
        n = _width(si)
        none = HairSample(alpha=dr.zeros(mi.Float, n), null_weight=dr.full(mi.Float, 1.0, n),
                          hair=dr.zeros(mi.Bool, n), wo=dr.zeros(mi.Vector3f, n),
                          glossy=dr.zeros(mi.Bool, n), pdf=dr.zeros(mi.Float, n),
                          weight=dr.zeros(mi.UnpolarizedSpectrum, n))
        uniform = none.pdf + 0.25 * INV_PI

        def outline(shell: Any, p: FurParams, alpha: mi.Float) -> tuple[Any, ...]:
            """The null event's weight and the hair met on the chord, where one is."""
            if not enabled[0]:
                alpha = dr.select(alpha > 0.0, 1.0, 0.0)
            if not hair_on:
                alpha = none.alpha
            a = dr.detach(alpha)
            null_weight = none.null_weight
            if dr.grad_enabled(alpha):  # its gradient that of 1 - alpha
                null_weight = dr.replace_grad(null_weight,
                                              (1.0 - alpha) / dr.maximum(1.0 - a, 1e-12))
            hair = active & (a > 0.0) & (sample1 < a)
            u = dr.select(hair, sample1 / dr.select(hair, a, 1.0), 0.0)
            if shell.m_fibre:
                wo, glossy = fibre.sample_fibre(si.wi, p.tangent, p.exponent,
                                                shell._p_spec(p), u, sample2)
            else:
                wo = mi.warp.square_to_uniform_sphere(sample2)
                glossy = none.glossy
            pdf = shell._hair_pdf(si, p, wo, uniform)
            hair &= pdf > 0.0
            value = shell._hair_value(ctx, si, p, wo, enabled, hair)
            weight = mi.UnpolarizedSpectrum(  # the spectrum's own type, as in _eval
                value / dr.select(hair, pdf, 1.0) * (alpha / dr.select(hair, a, 1.0)))
            return tuple(HairSample(a, null_weight, hair, wo, glossy, pdf, weight))

        return HairSample(*self._outline(si, chord, outline, tuple(none)))

    def to_string(self) -> str:
        return (f'FakeFurShell[fibre = {self.m_fibre}, '
                f'coat = {type(self.m_coat).__name__}]')


def make_shell_class(mi: ModuleType) -> type:
    """The ``fakefur_shell`` BSDF class for the active Mitsuba variant."""
    cls: Any = variant_class(mi.BSDF, FakeFurShellBSDF, 'FakeFurShell')
    sides = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
    cls.FLAGS_NULL = mi.BSDFFlags.Null | sides
    cls.FLAGS_DIFFUSE = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.DiffuseTransmission
                         | sides)
    cls.FLAGS_GLOSSY = (mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.GlossyTransmission
                        | sides)
    return cls
