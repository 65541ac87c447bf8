"""Multiple scattering: the light that single scattering loses, back as diffuse light.

The white coat's directional albedo by fixed quadratures over the coat's own
geometry, and the geometric series of bounces that colours what it loses
(docs/MODEL.md, "Multiple scattering").
"""

from __future__ import annotations

import math
from typing import Optional

import drjit as dr

from .curved import height, normal_curvature, rise
from .core import (EPS, Float, FurParams, INV_PI, LAYER_TZ_MIN, Spectrum, Vector,
                   cos_power_integral, coverage, depth_shadow, f_surface, hair_sine, opacity,
                   opacity_ratio, spread_exponent, spread_sine, spread_sine_gain)


# Quadrature of the hemisphere: a product rule, Gauss-Legendre in z = cos(theta) (its
# nodes crowd the horizon, where the opacity and f_surf change fastest) times equal
# azimuths; ((x, y, z), weight) constants baked into the kernel, weights summing to 1
# (int g dOmega = 2 pi sum w g).
MS_AZIMUTHS = 3


_GL_Z = ((-0.9324695142031521, 0.1713244923791704), (-0.6612093864662645, 0.3607615730481386),
         (-0.2386191860831909, 0.4679139345726910), (0.2386191860831909, 0.4679139345726910),
         (0.6612093864662645, 0.3607615730481386), (0.9324695142031521, 0.1713244923791704))


def _quadrature_point(i: int, x: float, j: int) -> tuple[float, float, float]:
    """Node x of z-row i (in [-1, 1]), azimuth j (rows staggered by half a step)."""
    z = 0.5 + 0.5 * x
    r = math.sqrt(1 - z * z)
    phi = 2 * math.pi * (j + 0.5 + 0.5 * (i % 2)) / MS_AZIMUTHS
    return (r * math.cos(phi), r * math.sin(phi), z)


MS_QUADRATURE = tuple((_quadrature_point(i, x, j), 0.5 * w / MS_AZIMUTHS)
                      for i, (x, w) in enumerate(_GL_Z) for j in range(MS_AZIMUTHS))


def quadrature(t: Vector) -> list[tuple[Vector, float]]:
    """MS_QUADRATURE turned about the normal to the azimuth of ``t`` (the hair): the
    rule's directions then sit where they sit against the hair in every shading frame,
    so that what it integrates does not depend on the frame's x axis. ((q, weight)
    pairs, q a vector of t's type; a hair along the normal keeps the frame's azimuth.)"""
    r = dr.sqrt(t.x * t.x + t.y * t.y)
    flat = r > EPS
    inv = 1.0 / dr.select(flat, r, 1.0)
    c, s = dr.select(flat, t.x * inv, 1.0), dr.select(flat, t.y * inv, 0.0)
    vec = type(t)
    return [(vec(c * qx - s * qy, s * qx + c * qy, qz), wq)
            for (qx, qy, qz), wq in MS_QUADRATURE]


# The highlight's longitudinal offset beta: 6-point Gauss-Legendre, weighted by the lobe
# cos^p(beta) / B(p), over the offsets within MS_BETA_SIGMAS of its width 1 / sqrt(p + 2)
# at which some of the cone is above the skin (a lobe the horizon cuts is no Gaussian).
MS_BETA = ((-0.9324695142031521, 0.1713244923791704), (-0.6612093864662645, 0.3607615730481386),
           (-0.2386191860831909, 0.4679139345726910), (0.2386191860831909, 0.4679139345726910),
           (0.6612093864662645, 0.3607615730481386), (0.9324695142031521, 0.1713244923791704))
MS_BETA_SIGMAS = 3.5


# The cone's azimuth above the horizon, [0, phi_max], in two arcs split where L.z falls
# to w_max: Gauss-Legendre, the midpoint where f_surf is 1, 2 points on the arc where it
# turns down to the horizon.
MS_PHI_FLAT = ((0.0, 2.0),)
MS_PHI_EDGE = ((-0.5773502691896257, 1.0), (0.5773502691896257, 1.0))


def white_weights(p: FurParams) -> tuple[Float, Float]:
    """K_d^w, K_s^w: the hair's diffuse and highlight weights of the white coat (sum 1)."""
    k = p.kd + p.ks
    ok = k > 0.0
    inv = 1.0 / dr.select(ok, k, 1.0)
    return dr.select(ok, p.kd * inv, 0.5), dr.select(ok, p.ks * inv, 0.5)


def path_ratio(q: Vector, p: FurParams) -> Optional[Float]:
    """Over curved skin (p.curvature), how much sooner the path from the skin along q
    leaves the layer than over flat skin: rise(q.z, kappa_q, top) q.z / top
    (:mod:`fakefur_mi.model.curved`), by which the rule's x(q) is scaled; None over flat
    skin. (The hairs' climb and thinning, which curved_coverage counts too, are left
    out: the rule's directions need the cheap part.)"""
    if p.curvature is None:
        return None
    k = p.curvature
    tz = dr.maximum(p.tangent.z, LAYER_TZ_MIN)
    top = height(tz, dr.maximum(normal_curvature(p.tangent, k), 0.0),
                        p.length)
    kappa = dr.maximum(normal_curvature(q, k), 0.0)
    c = dr.maximum(q.z, EPS)
    return rise(c, kappa, top) * c / dr.maximum(top, 1e-30)


def coat_quadrature(p: FurParams, x_e: Float) -> tuple[Float, Float, Float, Float]:
    """(S, h_1, h_u, d_1): the white coat's integrals over the hemisphere of L
    (docs/MODEL.md, "Multiple scattering"), ``x_e`` the coat's x(E):

    S   = int (1 - alpha(L)) L.z / pi            (the skin's albedo under the coat),
    h_1 = int shadow(E, L) f_surf(L.z) |T x L| / int |T x L|   (the up half of the first
          hair seen from E: what reaches the top of the coat from its depth),
    h_u = the same for a hair at a depth uniform in the coat (the chain's later hairs),
    d_1 = the first hair's down half: what reaches the skin from its depth.

    Each as a ratio to the same rule applied to int |T x L|, so that it is exact where
    nothing shadows the hair. With Goldman's shadow (``p.depth_shadow`` False) the hair
    has no depth: h_1 = h_u = d_1 = int (1 - s alpha(L)) f_surf |T x L| / int |T x L|.
    """
    t = p.tangent
    x0 = p.density * p.hair_area
    s_acc = 0.0
    h1_acc = 0.0
    hu_acc = 0.0
    d1_acc = 0.0
    w_acc = 0.0
    if p.depth_shadow:
        # the first hair's depth u has the density x_E e^(-x_E u) / alpha(E); from there
        # the skin is e^(-y (1 - u)) away along -L (y = 2 s x(L)): the mean is
        # e^(-min(x_E, y)) q(|x_E - y|) / q(x_E) (Poisson, q = opacity_ratio)
        q_e = opacity_ratio(x_e, 0.0)
    for q, wq in quadrature(t):
        s_tl = hair_sine(q, t, p.spread)  # |T x L|, or its mean over the spread
        x_l = x0 * s_tl / q.z
        ratio = path_ratio(q, p)
        if ratio is not None:
            x_l = x_l * ratio
        a = opacity(x_l, p.hair_count)
        s_acc = s_acc + (wq * q.z) * a
        w_t = wq * s_tl
        # f_surf darkens the light that reaches a hair, not the light that leaves it
        w_f = w_t * f_surface(q.z, p.surface_attenuation, p.surface_cos_min,
                              p.surface_cos_max)
        if p.depth_shadow:
            y = 2.0 * p.shadow * x_l
            h1_acc = h1_acc + w_f * depth_shadow(p.shadow, x_e, x_l, p.hair_count)
            hu_acc = hu_acc + w_t * opacity_ratio(y, p.hair_count)
            down = (dr.exp(-dr.minimum(x_e, y)) * opacity_ratio(dr.abs(x_e - y), 0.0)
                    / q_e)
            d1_acc = d1_acc + w_t * dr.minimum(down, 1.0)
        else:
            h1_acc = h1_acc + w_f * (1.0 - p.shadow * a)
            hu_acc = hu_acc + w_t * (1.0 - p.shadow * a)
        w_acc = w_acc + w_t
    s_skin = 1.0 - 2.0 * s_acc  # int alpha L.z / pi = 2 sum w alpha z
    inv_w = 1.0 / dr.maximum(w_acc, EPS)
    h_u = hu_acc * inv_w
    if not p.depth_shadow:
        return s_skin, h1_acc * inv_w, h_u, h_u
    return s_skin, h1_acc * inv_w, h_u, d1_acc * inv_w


def coat_highlight(v: Vector, p: FurParams, x_v: Float) -> Float:
    """g_s(V) = int shadow(V, L) f_surf(L.z) psi_s(V, L) / (K_s C_p) dL: the white
    highlight's albedo as shadowed, over its cone (offset beta, azimuth above the
    horizon); shadow(V, L) at the hair's depth (``x_v`` = x(V), ``p.depth_shadow``) or
    Goldman's 1 - s alpha(L)."""
    t = p.tangent
    x0 = p.density * p.hair_area
    c_tv = dr.dot(t, v)
    s_tv = dr.norm(dr.cross(t, v))
    r_t = dr.sqrt(dr.maximum(1.0 - t.z * t.z, 1e-12))
    theta_v = dr.atan2(s_tv, c_tv)           # V's angle from T
    theta_t = dr.atan2(r_t, t.z)             # T's angle from N
    # over a spread coat: the lobe at its azimuth-mean width (kappa = 0) and gain
    # (docs/MODEL.md, "A spread of hair directions")
    exponent = (p.exponent if p.spread is None
                else spread_exponent(p.exponent, p.spread, 0.0))
    reach = MS_BETA_SIGMAS * dr.rsqrt(exponent + 2.0)
    inv_b = 1.0 / cos_power_integral(exponent)
    # theta_L = pi - theta_V - beta in [0, pi]; the cone's top, at theta_L - theta_T from
    # N, above the skin
    lo = dr.maximum(dr.maximum(-0.5 * math.pi, -reach),
                    dr.maximum(0.5 * math.pi - theta_v - theta_t, -theta_v))
    hi = dr.minimum(dr.minimum(0.5 * math.pi, reach),
                    dr.minimum(1.5 * math.pi - theta_v - theta_t, math.pi - theta_v))
    span = dr.maximum(hi - lo, 0.0)
    total = 0.0
    for node, wb in MS_BETA:
        beta = lo + span * (0.5 + 0.5 * node)
        s_b, c_b = dr.sincos(beta)
        c_b = dr.maximum(c_b, EPS)
        lobe = (0.5 * wb) * span * dr.exp(exponent * dr.log(c_b)) * inv_b
        c_l = s_tv * s_b - c_tv * c_b
        s_l = dr.maximum(s_tv * c_b + c_tv * s_b, 0.0)
        s_hair = s_l if p.spread is None else spread_sine(s_l, c_l, p.spread)
        mu = c_l * t.z                     # the cone's L.z = mu + rho cos(phi)
        rho = s_l * r_t
        wide = rho > EPS
        inv_rho = 1.0 / dr.select(wide, rho, 1.0)
        # acos clamped inside (-1, 1), so that its derivative stays finite (at 1e-7 from
        # +-1: 1e-6 moved the arc by 1.4e-3 rad, which M(E) passes on)
        phi_max = dr.select(wide, dr.acos(dr.clip(-mu * inv_rho, -1.0 + 1e-7, 1.0 - 1e-7)),
                            dr.select(mu > 0.0, math.pi, 0.0))
        # the arc where f_surf is 1 (L.z >= w_max), then the one down to the horizon
        phi_c = dr.select(wide, dr.acos(dr.clip((p.surface_cos_max - mu) * inv_rho,
                                                -1.0 + 1e-7, 1.0 - 1e-7)),
                          dr.select(mu >= p.surface_cos_max, phi_max, 0.0))
        phi_c = dr.minimum(phi_c, phi_max)
        arc = 0.0
        for start, width, nodes in ((0.0, phi_c, MS_PHI_FLAT), (phi_c, phi_max - phi_c,
                                                               MS_PHI_EDGE)):
            for node_p, wp in nodes:
                z = dr.maximum(mu + rho * dr.cos(start + width * (0.5 + 0.5 * node_p)), EPS)
                x_l = x0 * s_hair / z
                shadow = (depth_shadow(p.shadow, x_v, x_l, p.hair_count) if p.depth_shadow
                          else 1.0 - p.shadow * opacity(x_l, p.hair_count))
                arc = arc + (0.5 * wp) * width * shadow * f_surface(
                    z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max)
        total = total + lobe * s_l * arc * (1.0 / math.pi)
    if p.spread is not None:
        total = total * spread_sine_gain(s_tv, c_tv, p.spread) * dr.exp(0.5 * p.spread)
    return total


def multiple_scattering(e: Vector, l: Vector, p: FurParams, alpha_e: Float,
                        x_e: Float) -> Spectrum:
    """The light the single-scattering model misses, back as multiply scattered light:
    M(E) L.z / pi (:func:`multiple_scattering_albedo` times L.z / pi)."""
    return multiple_scattering_albedo(e, p, alpha_e, x_e) * (dr.maximum(l.z, 0.0) * INV_PI)


def multiple_scattering_albedo(e: Vector, p: FurParams, alpha_e: Float,
                               x_e: Float) -> Spectrum:
    """M(E): the coat's albedo from the chain of bounces between hair and skin, less
    what the coat's single scattering returns (:func:`multiple_scattering_series`)."""
    return multiple_scattering_series(e, p, alpha_e, x_e)[0]


def multiple_scattering_series(e: Vector, p: FurParams, alpha_e: Float,
                               x_e: Float) -> tuple[Spectrum, Spectrum]:
    """(M(E), 1 - E(E)): the multiple-scattering albedo and what the white coat's single
    scattering loses, whose ratio colours the light that the fur layer's single
    scattering loses (``alpha_e``, ``x_e``: alpha(E) and x(E)).

    The first hair seen from E (a fibre: half its diffuse light up, whose h_1 leaves;
    its highlight's g_s(E) leaves) keeps back L_1 = f (K_d C_h (1 - h_1/2) + K_s C_p
    (1 - g_s)) of its single scattering; of the white hair's share 1 - e_1 that it keeps
    back (e_1 = K_d^w h_1/2 + K_s^w g_s) the down half's d_1/2 reaches the skin, the rest
    a hair. Then R_K, R_H (:func:`bounce_deficits`) with the later hairs' h_u:

        M = alpha(E) L_1 (sigma_1 R_K + (1 - sigma_1) R_H) + (1 - alpha(E)) a_s (1 - S) R_H,
        sigma_1 = (d_1 / 2) / (1 - e_1),

    a sum of terms >= 0 (no cancellation in float32). For the white coat it is
    alpha(E) (1 - e_1) + (1 - alpha(E)) (1 - S) = 1 - E(E): what single scattering loses."""
    kd_w, ks_w = white_weights(p)
    s_skin, h_1, h_u, d_1 = coat_quadrature(p, x_e)
    g_s = coat_highlight(e, p, x_e)
    escape = kd_w * (0.5 * h_1) + ks_w * g_s   # e_1: the white first hair's escape
    lost = dr.clip(1.0 - (alpha_e * escape + (1.0 - alpha_e) * s_skin), 0.0, 1.0)
    f_dir = 0.5 * (p.reflect + p.transmit)
    hair = (p.hair_color * p.kd + p.specular_color * p.ks) * f_dir
    a_h = dr.clip(hair, 0.0, 1.0)
    a_s = dr.clip(p.skin_color * p.kd_skin, 0.0, 1.0)
    u_h, u_k = bounce_deficits(a_h, a_s, h_u, s_skin)
    # L_1: the first hair's light that single scattering keeps back (less a_h's clip)
    kept = dr.maximum(f_dir * (p.hair_color * (p.kd * (1.0 - 0.5 * h_1))
                               + p.specular_color * (p.ks * (1.0 - g_s))) - (hair - a_h),
                      0.0)
    held = dr.maximum(1.0 - escape, EPS)
    sigma_1 = dr.clip(0.5 * d_1 / held, 0.0, 1.0)
    at_hair = kept * (sigma_1 * (1.0 - u_k) + (1.0 - sigma_1) * (1.0 - u_h))
    at_skin = a_s * (1.0 - s_skin) * (1.0 - u_h)
    return dr.maximum(alpha_e * at_hair + (1.0 - alpha_e) * at_skin, 0.0), lost


def bounce_deficits(a_h: Spectrum, a_s: Spectrum, h: Float,
                    s_skin: Float) -> tuple[Spectrum, Spectrum]:
    """(1 - R_H, 1 - R_K) of the chain of bounces between hair and skin: an event at a
    hair (albedo a_h) sends half its light up, which leaves the coat with the white
    hair's escape h, and half down, which reaches the skin with the same h; the rest
    meets another hair. The skin's light (albedo a_s) leaves with S and meets a hair
    otherwise. R_H, R_K, the coloured chance that an event's light leaves at last,
    solve R_H = a_h (h/2 + h/2 R_K + (1 - h) R_H), R_K = a_s (S + (1 - S) R_H):

        1 - R_H = ((1 - a_h) + a_h h (1 - a_s) / 2) / ((1 - a_h) + a_h h (1 - a_s (1 - S) / 2))
        1 - R_K = (1 - a_s) + a_s (1 - S) (1 - R_H)

    sums of terms >= 0, and 0 for a white coat whatever h."""
    num = (1.0 - a_h) + (0.5 * h) * a_h * (1.0 - a_s)
    den = (1.0 - a_h) + h * a_h * (1.0 - 0.5 * a_s * (1.0 - s_skin))
    u_h = dr.clip(num / dr.maximum(den, 1e-12), 0.0, 1.0)
    u_k = (1.0 - a_s) + a_s * (1.0 - s_skin) * u_h
    return u_h, u_k


def hair_loss_colour(e: Vector, p: FurParams) -> Spectrum:
    """The colour of the light that single scattering loses at a hair seen from E:
    M(E) / (1 - E(E)) with alpha(E) = 1 (:func:`multiple_scattering_series`), in
    [0, 1]; 1 for the white coat. The fur layer's outline, where the ray meets a hair,
    colours the light its single scattering loses with it (the hair's depth from x(E)
    over flat skin)."""
    m, lost = multiple_scattering_series(e, p, 1.0,
                                         coverage(e, p.tangent, p.density, p.hair_area,
                                                  p.spread))
    return dr.clip(m / dr.maximum(lost, 1e-6), 0.0, 1.0)
