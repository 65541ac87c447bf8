"""Multiple scattering: the light that single scattering loses, back as diffuse light.

The white coat's directional albedo by fixed quadratures over the coat's own
geometry, and the geometric series of bounces that colours what it loses
(docs/MODEL.md, "Multiple scattering").
"""

import math

import drjit as dr

from .core import EPS, INV_PI, cos_power_integral, f_surface, opacity


# Quadrature of the hemisphere: a product rule, Gauss-Legendre in z = cos(theta) (its
# nodes crowd the horizon, where the opacity and f_surf change fastest) times equal
# azimuths; ((x, y, z), weight) constants baked into the kernel, weights summing to 1
# (int g dOmega = 2 pi sum w g).
MS_AZIMUTHS = 3


_GL_Z = ((-0.9324695142031521, 0.1713244923791704), (-0.6612093864662645, 0.3607615730481386),
         (-0.2386191860831909, 0.4679139345726910), (0.2386191860831909, 0.4679139345726910),
         (0.6612093864662645, 0.3607615730481386), (0.9324695142031521, 0.1713244923791704))


def _quadrature_point(i, x, j):
    """Node x of z-row i (in [-1, 1]), azimuth j (rows staggered by half a step)."""
    z = 0.5 + 0.5 * x
    r = math.sqrt(1 - z * z)
    phi = 2 * math.pi * (j + 0.5 + 0.5 * (i % 2)) / MS_AZIMUTHS
    return (r * math.cos(phi), r * math.sin(phi), z)


MS_QUADRATURE = tuple((_quadrature_point(i, x, j), 0.5 * w / MS_AZIMUTHS)
                      for i, (x, w) in enumerate(_GL_Z) for j in range(MS_AZIMUTHS))


def quadrature(t):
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


def white_weights(p):
    """K_d^w, K_s^w: the hair's diffuse and highlight weights of the white coat (sum 1)."""
    k = p.kd + p.ks
    ok = k > 0.0
    inv = 1.0 / dr.select(ok, k, 1.0)
    return dr.select(ok, p.kd * inv, 0.5), dr.select(ok, p.ks * inv, 0.5)


def coat_quadrature(p, kd_w):
    """(S, H_d, mean_alpha): the direction-independent integrals of the white coat.

    S = int (1 - alpha(L)) L.z / pi  (the skin's albedo under the coat),
    H_d = K_d^w int (1 - s alpha(L)) f_surf(L.z) |T x L| 2 / pi^2  (the hair's diffuse,
          as a ratio to the quadrature of the same integral without the shadowing),
    mean_alpha = 1 - S (the coat's cosine-weighted opacity).
    """
    t = p.tangent
    x0 = p.density * p.hair_area
    s_acc = 0.0
    h_acc = 0.0
    w_acc = 0.0
    for q, wq in quadrature(t):
        s_tl = dr.norm(dr.cross(t, q))
        a = opacity(x0 * s_tl / q.z, p.hair_count)
        s_acc = s_acc + (wq * q.z) * a
        h_acc = h_acc + wq * (1.0 - p.shadow * a) * s_tl * f_surface(
            q.z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max)
        w_acc = w_acc + wq * s_tl
    mean_alpha = 2.0 * s_acc  # int alpha L.z / pi = 2 sum w alpha z
    # H_d as a ratio to the same quadrature of int |T x L| 2 / pi^2 = 1: exact where
    # nothing shadows the hair, whatever the points
    h_d = kd_w * h_acc / dr.maximum(w_acc, EPS)
    return 1.0 - mean_alpha, h_d, mean_alpha


def coat_highlight(v, p, ks_w):
    """H_s(V) = K_s^w int (1 - s alpha(L)) f_surf(L.z) psi_s(V, L) / K_s: the white
    highlight's albedo, over its cone (offset beta, azimuth above the horizon)."""
    t = p.tangent
    x0 = p.density * p.hair_area
    c_tv = dr.dot(t, v)
    s_tv = dr.norm(dr.cross(t, v))
    r_t = dr.sqrt(dr.maximum(1.0 - t.z * t.z, 1e-12))
    theta_v = dr.atan2(s_tv, c_tv)           # V's angle from T
    theta_t = dr.atan2(r_t, t.z)             # T's angle from N
    reach = MS_BETA_SIGMAS * dr.rsqrt(p.exponent + 2.0)
    # theta_L = pi - theta_V - beta in [0, pi]; the cone's top, at theta_L - theta_T from
    # N, above the skin
    lo = dr.maximum(dr.maximum(-0.5 * math.pi, -reach),
                    dr.maximum(0.5 * math.pi - theta_v - theta_t, -theta_v))
    hi = dr.minimum(dr.minimum(0.5 * math.pi, reach),
                    dr.minimum(1.5 * math.pi - theta_v - theta_t, math.pi - theta_v))
    span = dr.maximum(hi - lo, 0.0)
    inv_b = 1.0 / cos_power_integral(p.exponent)
    total = 0.0
    for node, wb in MS_BETA:
        beta = lo + span * (0.5 + 0.5 * node)
        s_b, c_b = dr.sincos(beta)
        c_b = dr.maximum(c_b, EPS)
        lobe = (0.5 * wb) * span * dr.exp(p.exponent * dr.log(c_b)) * inv_b
        c_l = s_tv * s_b - c_tv * c_b
        s_l = dr.maximum(s_tv * c_b + c_tv * s_b, 0.0)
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
                a = opacity(x0 * s_l / z, p.hair_count)
                arc = arc + (0.5 * wp) * width * (1.0 - p.shadow * a) * f_surface(
                    z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max)
        total = total + lobe * s_l * arc * (1.0 / math.pi)
    return ks_w * total


def multiple_scattering(e, l, p, alpha_e):
    """The light the single-scattering model misses, back as multiply scattered light:
    M(E) L.z / pi (:func:`multiple_scattering_albedo` times L.z / pi)."""
    return multiple_scattering_albedo(e, p, alpha_e) * (dr.maximum(l.z, 0.0) * INV_PI)


def multiple_scattering_albedo(e, p, alpha_e):
    """M(E) = max(0, A(E) - E_1(E)): the coat's albedo from the chain of bounces
    between hair and skin (:func:`bounce_deficits`),

        A(E) = alpha(E) a_h (e/2 + h/2 R_K + (1 - e/2 - h/2) R_H) + (1 - alpha(E)) R_K,

    e = K_d^w h + K_s^w g_s(E) the white hair's escape seen from E, less the
    single-scattering model's own coloured albedo E_1(E) by the same integrals
    (``alpha_e`` is alpha(E)). For the white coat A = 1 and E_1 = E(E): M = 1 - E(E),
    what single scattering loses."""
    return multiple_scattering_series(e, p, alpha_e)[0]


def multiple_scattering_series(e, p, alpha_e):
    """(M(E), 1 - E(E)): the multiple-scattering albedo (:func:`multiple_scattering_albedo`)
    and what the white coat's single scattering loses, whose ratio colours the light
    that the fur layer's single scattering loses.

    M = A(E) - E_1(E), written without its cancellation: the hair's part as its
    coloured single-scattering loss less what the chain's deficits 1 - R_H, 1 - R_K
    keep back, the skin's as a_s (1 - S) R_H, so that float32 keeps M's digits where
    it is small against A and E_1."""
    kd_w, ks_w = white_weights(p)
    s_skin, h, _ = coat_quadrature(p, 1.0)
    g_s = coat_highlight(e, p, 1.0)
    escape = kd_w * h + ks_w * g_s          # e: the white hair's escape seen from E
    lost = dr.clip(1.0 - (alpha_e * escape + (1.0 - alpha_e) * s_skin), 0.0, 1.0)
    f_dir = 0.5 * (p.reflect + p.transmit)
    hair = (p.hair_color * p.kd + p.specular_color * p.ks) * f_dir
    a_h = dr.clip(hair, 0.0, 1.0)
    a_s = dr.clip(p.skin_color * p.kd_skin, 0.0, 1.0)
    u_h, u_k = bounce_deficits(a_h, a_s, h, s_skin)
    # a_h less E_1's hair part: the hair's coloured loss (less a_h's clip, if any)
    hair_lost = (f_dir * (p.hair_color * (p.kd * (1.0 - h))
                          + p.specular_color * (p.ks * (1.0 - g_s))) - (hair - a_h))
    at_hair = hair_lost - a_h * (0.5 * h * u_k + (1.0 - 0.5 * escape - 0.5 * h) * u_h)
    at_skin = a_s * (1.0 - s_skin) * (1.0 - u_h)
    return dr.maximum(alpha_e * at_hair + (1.0 - alpha_e) * at_skin, 0.0), lost


def bounce_deficits(a_h, a_s, h, s_skin):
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


def hair_loss_colour(e, p):
    """The colour of the light that single scattering loses at a hair seen from E:
    M(E) / (1 - E(E)) with alpha(E) = 1 (:func:`multiple_scattering_series`), in
    [0, 1]; 1 for the white coat. The fur layer's outline, where the ray meets a hair,
    colours the light its single scattering loses with it."""
    m, lost = multiple_scattering_series(e, p, 1.0)
    return dr.clip(m / dr.maximum(lost, 1e-6), 0.0, 1.0)
