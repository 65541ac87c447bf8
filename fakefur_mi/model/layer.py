"""The fur layer past the skin: chords through the layer, its shadow, its lost light.

Where a ray passes the skin inside the layer of hair (the outline), it crosses a
fibre medium of the coat's hairs (docs/MODEL.md, "The fur layer past the skin" and
"The hair met"): the ``fakefur_shell`` BSDF calls these.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import drjit as dr

from .core import (EPS, Float, LAYER_TZ_MIN, LayerEnd, Mask, TINY, Vector, expm1, layer_taper,
                   opacity)
from .curved import hair_field_spread, height, normal_curvature, rise
from .multiple import quadrature


def layer_height(length: Float, t_z: Float) -> Float:
    """h = l max(T_z, z_min): the height of the layer that straight hairs of length l
    along T fill, standing on the skin."""
    return length * dr.maximum(t_z, LAYER_TZ_MIN)


def layer_extinction(w: Vector, t: Vector, density: Float, area: Float,
                     length: Float) -> Float:
    """sigma(w) = D A_h |w x T| / h: the expected number of hairs a straight path
    along w meets per unit length in the layer (D/h roots per unit volume, each
    showing A_h |w x T| to the path). Crossing the layer, sigma h / w.z = x(w), the
    coverage of MODEL.md. ``t`` unit; ``w`` and ``t`` in the same frame."""
    return density * area * dr.norm(dr.cross(w, t)) / layer_height(length, t.z)


def layer_spread(spread: Float, z: Float) -> Float:
    """1 / (1 + (S - 1) z): how the hairs thin out with the height fraction z over a
    curved skin, S the ratio of the layer's top area to the skin's under it (1 on flat
    skin; (1 + h/R)^2 over a sphere of radius R)."""
    return 1.0 / dr.maximum(1.0 + (spread - 1.0) * z, 1e-3)


def rotate(v: Vector, k: Vector, angle: Float) -> Vector:
    """v turned by ``angle`` about the unit axis k (Rodrigues)."""
    s, c = dr.sincos(angle)
    return v * c + dr.cross(k, v) * s + k * (dr.dot(k, v) * (1.0 - c))


# Gauss-Legendre nodes and weights on [0, 1] for the chord's optical depth
LAYER_NODES = ((0.0694318442029737, 0.1739274225687269),
               (0.3300094782075719, 0.3260725774312731),
               (0.6699905217924281, 0.3260725774312731),
               (0.9305681557970263, 0.1739274225687269))


# Gauss-Legendre nodes and weights on [0, 1] for the shadow's optical depth
SHADOW_NODES = ((0.21132486540518713, 0.5), (0.7886751345948129, 0.5))


def _chord_turn(a: LayerEnd, b: LayerEnd) -> tuple[Vector, Float, Mask]:
    """(k, turn, turning): the unit axis n_a x n_b about which the frame turns between
    a chord's ends, the angle, and whether it turns at all."""
    axis = dr.cross(a.n, b.n)
    a2 = dr.squared_norm(axis)
    turning = a2 > EPS * EPS
    k = axis * dr.rsqrt(dr.select(turning, a2, 1.0))
    turn = dr.safe_acos(dr.clip(dr.dot(a.n, b.n), -1.0, 1.0))
    return k, turn, turning


def _mix(a: LayerEnd, b: LayerEnd, f: Float) -> LayerEnd:
    """The layer's parameters at the fraction f between the ends a and b, interpolated:
    a LayerEnd without n and t."""
    g = 1.0 - f
    names: tuple[str, ...] = ('density', 'hair_area', 'length', 'radius_base', 'radius_tip',
                              'spread', 'kappa_t')
    if a.divergence is not None:  # the coat gives both ends or neither
        names += ('divergence',)
    return LayerEnd(**{name: getattr(a, name) * g + getattr(b, name) * f for name in names})


def _hairs_at(d: Vector, n: Vector, t: Vector, t_z: Float, z: Float, q: LayerEnd,
              top: Float) -> tuple[Float, Vector, Vector]:
    """The hairs at height z over skin of normal n, their roots' direction's azimuth
    about n that of t and its elevation t_z, parameters q (a LayerEnd), the layer's top
    ``top`` (layer_top of them): (sigma, t_e, root), the extinction along d there (as
    :func:`layer_chord` says), the hairs' direction there and the roots' unit
    direction."""
    tan = t - n * dr.dot(t, n)
    tan2 = dr.squared_norm(tan)
    lying = tan2 > EPS * EPS
    tan = tan * dr.rsqrt(dr.select(lying, tan2, 1.0))
    kappa = q.kappa_t
    tz = dr.maximum(t_z, LAYER_TZ_MIN)
    z = dr.clip(z, 0.0, top)
    # how far along them, how steep they stand there
    along = dr.minimum(rise(tz, kappa, z), q.length)
    climb = kappa * along / (1.0 + kappa * z)
    sin_e = dr.clip(tz / (1.0 + kappa * z) + climb, tz, 1.0)
    sin_d = dr.clip(t_z / (1.0 + kappa * z) + climb, -1.0, 1.0)

    # the unit direction at elevation ``sin`` with the roots' azimuth
    def towards(sin: Float) -> Vector:
        return dr.select(lying, n * sin + tan * dr.sqrt(dr.maximum(1.0 - sin * sin, 0.0)),
                         n * dr.sign(t_z))

    t_e = towards(sin_d)
    sigma = (q.density * q.hair_area / q.length * dr.norm(dr.cross(d, t_e)) / sin_e
             * layer_taper(q.radius_base, q.radius_tip, along / dr.maximum(q.length, TINY))
             * layer_spread(q.spread, z / top))
    if q.divergence is not None:  # the hair field's own spreading
        sigma = sigma * hair_field_spread(q.divergence, along)
    return sigma, t_e, towards(t_z)


def _chord_point(d: Vector, a: LayerEnd, b: LayerEnd, distance: Float,
                 turn_: tuple[Vector, Float, Mask],
                 f: float) -> tuple[Vector, Vector, Float, Float, LayerEnd, Float]:
    """The layer on the chord at the fraction f: (n, t, t_z, z, q, top), the normal
    there, the hairs' roots' direction (its azimuth; not unit), their elevation, the
    chord's height above the skin, the parameters there and the layer's top."""
    k, turn, turning = turn_
    assert a.n is not None and a.t is not None and b.n is not None and b.t is not None
    g = 1.0 - f
    n = dr.normalize(rotate(a.n, k, f * turn) * g + rotate(b.n, k, -g * turn) * f)
    t = rotate(a.t, k, f * turn) * g + rotate(b.t, k, -g * turn) * f
    n = dr.select(turning, n, dr.normalize(a.n * g + b.n * f))
    t = dr.select(turning, t, a.t * g + b.t * f)
    # the hair's elevation interpolated, its azimuth about n from the blend
    t_z = dr.clip(dr.dot(a.t, a.n) * g + dr.dot(b.t, b.n) * f, -1.0, 1.0)
    q = _mix(a, b, f)
    # the circle through both ends with the normal's turn: radius rho
    rho = distance / (2.0 * dr.maximum(dr.sin(0.5 * turn), 1e-6))
    c = distance * distance * f * g
    depth = c / (rho + dr.sqrt(dr.maximum(rho * rho - c, 0.0)))  # below the top
    top = layer_top(q.length, t_z, q.kappa_t)
    return n, t, t_z, top - depth, q, top


def layer_chord(d: Vector, a: LayerEnd, b: LayerEnd,
                distance: Float) -> tuple[Float, list[tuple[Float, LayerEnd]]]:
    """(tau, hairs) for the straight chord of length ``distance`` along d (world, unit)
    from the layer's top at end ``a`` to its top at end ``b`` (LayerEnd's): its
    optical depth by 4-point Gauss-Legendre, and where a ray along it meets its first
    hair: at each node, with the probability that the first hair is in the node's cell
    (its share of the weights) given a hair is met, e^-tau_before (1 - e^-tau_cell) /
    (1 - e^-tau), a list of (probability, LayerEnd with n, t the roots' direction, t_e
    the hairs' direction there, z the height above the skin, top the layer's top).

    Between the ends the frame turns about n_a x n_b, as over a sphere or a cylinder:
    the normal and each end's tangent are carried by that turn, and the chord dips
    below the top as a chord of a circle of the turn's curvature; density, hair area,
    length, radii, S and kappa_t are interpolated. Over curved skin (kappa_t > 0, the
    skin's normal curvature along the hair) the straight hairs climb away from it as in
    :func:`curved_path`: the top is their tips' height, and at height z they stand at
    sin e to the normal under them, steeper than at the root; kappa_t = 0 is the flat
    layer of height l max(T_z, z_min) (docs/MODEL.md, "The fur layer past the skin")."""
    turn_ = _chord_turn(a, b)
    tau = dr.zeros(type(distance))
    hairs = []
    for f, w in LAYER_NODES:
        n, t, t_z, z, q, top = _chord_point(d, a, b, distance, turn_, f)
        sigma, t_e, root = _hairs_at(d, n, t, t_z, z, q, top)
        step = w * sigma
        met = dr.exp(-tau * distance) * -expm1(-step * distance)
        tau += step
        hairs.append((met, dataclasses.replace(q, n=n, t=root, t_e=t_e,
                                               z=dr.clip(z, 0.0, top), top=top)))
    alpha = -expm1(-tau * distance)
    some = alpha > 0.0
    hairs = [(dr.select(some, met / dr.select(some, alpha, 1.0), w), hair)
             for (met, hair), (_, w) in zip(hairs, LAYER_NODES)]
    return tau * distance, hairs


def layer_top(length: Float, t_z: Float, kappa_t: Float) -> Float:
    """The fur layer's height: the tips of straight hairs of length l at elevation T_z
    (at least z_min) over skin of normal curvature kappa_t >= 0 along them (the flat
    l max(T_z, z_min) where kappa_t = 0)."""
    return height(dr.maximum(t_z, LAYER_TZ_MIN), kappa_t, length)


def _line_over_skin(z: Float, top: Float, kappa: Float,
                    mu: Float) -> tuple[Float, Float, Mask]:
    """(r0, s, meets): a straight line from height z in the layer of top ``top``, at
    cos mu to the normal, over skin whose normal section along it is a circle of radius
    R = 1/kappa (at most 1000 top: flat skin): r0 = R + z, its distance from the
    circle's centre; s, how far it runs to the layer's top (radius R + top); and
    whether it meets the skin first (going down)."""
    radius = 1.0 / dr.maximum(kappa, 1e-3 / top)
    r0 = radius + z
    # to the top: r0^2 + 2 r0 s mu + s^2 = (R + H)^2, the gap (R + H)^2 - r0^2 >= 0
    gap = (top - z) * (2.0 * radius + top + z)
    root = dr.sqrt(gap + dr.square(r0 * mu))
    out = dr.select(mu >= 0.0, gap / dr.maximum(root + r0 * mu, TINY), root - r0 * mu)
    # the skin, going down: where r0^2 mu^2 > z (2 R + z)
    meets = (mu < 0.0) & (dr.square(r0 * mu) > z * (2.0 * radius + z))
    return r0, out, meets


def layer_shadow(l: Vector, r: LayerEnd, kappa_l: Float, hair_count: Float) -> Float:
    """The layer's own shadow on the hair that a chord past the skin meets: the
    transmittance along L from the hair ``r`` (:func:`layer_chord`'s, in any frame with
    L), kappa_l >= 0 the skin's normal curvature along L.

    The skin's normal section along L is taken as a circle of radius R = 1/kappa_l (at
    most 1000 H: flat skin). From the hair, r.z above it, the straight line along L
    leaves the layer's top (radius R + H), or first meets the skin: then no light (0,
    as the integrator's shadow ray from the shell finds on a sphere). Its optical depth
    by 2-point Gauss-Legendre along it (within 1e-3 of 12 points in transmittance on
    the test sphere), the normal under each node turned as it turns over that circle
    and the hairs' roots carried with it. 1 - alpha of it (or ``hair_count``'s binomial
    form), as the coat's opacity (docs/MODEL.md, "The hair met")."""
    n = r.n
    top = layer_top(r.length, dr.dot(r.t, n), r.kappa_t)
    z = dr.clip(r.z, 0.0, top)
    mu = dr.clip(dr.dot(l, n), -1.0, 1.0)
    sin_mu = dr.sqrt(dr.maximum(1.0 - mu * mu, 0.0))
    r0, out, hit = _line_over_skin(z, top, kappa_l, mu)
    axis = dr.cross(n, l)
    a2 = dr.squared_norm(axis)
    k = axis * dr.rsqrt(dr.select(a2 > EPS * EPS, a2, 1.0))
    t_z = dr.clip(dr.dot(r.t, n), -1.0, 1.0)
    tau = dr.zeros(type(out))
    for f, w in SHADOW_NODES:
        s = f * out
        along_n, across = r0 + s * mu, s * sin_mu  # from the circle's centre
        radial = dr.sqrt(along_n * along_n + across * across)
        turn = dr.atan2(across, along_n)
        z_s = z + (2.0 * r0 * s * mu + s * s) / (radial + r0)
        sigma, _, _ = _hairs_at(l, rotate(n, k, turn), rotate(r.t, k, turn), t_z, z_s, r, top)
        tau += w * sigma
    return dr.select(hit, 0.0, 1.0 - opacity(tau * out, hair_count))


def layer_above(radius_base: Float, radius_tip: Float, z: Float) -> Float:
    """The share of a hair's side-on area above the height fraction z of the layer,
    for the linear taper of :func:`layer_taper`: int_z^1 w(u) du / w_mean."""
    mean = 0.5 * (radius_base + radius_tip)
    ok = mean > 0.0
    g = 1.0 - z
    above = radius_base * g + 0.5 * (radius_tip - radius_base) * (1.0 - z * z)
    return dr.select(ok, above / dr.select(ok, mean, 1.0), g)


def layer_lost(t: Vector, hairs: list[tuple[Float, LayerEnd]], hair_count: Float,
               curvature: Optional[tuple[Float, Float, Float]] = None) -> Float:
    """1 - R: the share of the light that the hair met in the layer scatters (as the
    white fibre) that single scattering loses, for the hair at the mean height of where
    the chord meets it (the ``hairs`` of :func:`layer_chord` and their probabilities,
    each with the layer's ``top`` there, in a frame whose z is the layer's normal; t
    the roots' unit direction in it; ``curvature`` the skin's shape operator in that
    frame, None on flat skin).

    R is the share that leaves the layer, by the coat's 18 directions over each
    hemisphere with the fibre's diffuse weight |T x L|, as a ratio to the same rule
    with nothing in the way (so that it is exact where nothing shadows the hair). From
    a hair at the height fraction z of the layer, light going up leaves through the
    hairs above it, a coat of coverage D A_h above(z) |L x T| / L.z (Goldman's, for the
    layer above z, thinned by the spread at the mean height above z); light going down
    meets the skin, or over curved skin (a circle of the normal curvature along L, as
    in :func:`layer_shadow`) passes above it and leaves after s through the layer's
    mean extinction D A_h |L x T| / H (docs/MODEL.md, "The hair met": multiple
    scattering)."""
    vec = type(t)
    up, down = [], []
    norm = 0.0
    for q, wq in quadrature(t):
        below = vec(q.x, q.y, -q.z)
        s_up = dr.norm(dr.cross(t, q))
        s_down = dr.norm(dr.cross(t, below))
        up.append((wq * s_up, s_up / q.z))
        if curvature is not None:
            kappa = dr.maximum(normal_curvature(below, curvature), 0.0)
            down.append((wq * s_down, s_down, -q.z, kappa))
        norm = norm + wq * (s_up + s_down)
    # the hair at the chord's mean height (lost is nearly linear in it), with the
    # parameters there
    def mean(f: Callable[[LayerEnd], Float]) -> Float:
        return sum(w * f(hair) for w, hair in hairs)

    top = mean(lambda h: h.top)
    z_abs = dr.clip(mean(lambda h: h.z), 0.0, top)
    z = z_abs / dr.maximum(top, TINY)
    x = mean(lambda h: h.density * h.hair_area)
    # the hairs above z, thinned by the spread at their mean height
    x0 = x * layer_above(mean(lambda h: h.radius_base), mean(lambda h: h.radius_tip),
                         z) * layer_spread(mean(lambda h: h.spread), 0.5 * (1.0 + z))
    leave = 0.0
    for wk, g in up:
        leave = leave + wk * (1.0 - opacity(x0 * g, hair_count))
    for wk, s_tl, mu, kappa in down:
        _, out, meets = _line_over_skin(z_abs, top, kappa, mu)
        through = 1.0 - opacity(x * s_tl / dr.maximum(top, TINY) * out, hair_count)
        leave = leave + wk * dr.select(meets, 0.0, through)
    lost = 1.0 - leave / dr.maximum(norm, EPS)
    return dr.clip(lost, 0.0, 1.0)
