"""Curved skin: the path from the skin through the layer over a curved surface.

Goldman's skin is flat; over a convex skin a path leaves the layer of hair sooner,
most at grazing, and straight hairs climb away from the skin
(docs/MODEL.md, "Curved skin" and "The hair field's divergence").
"""

from __future__ import annotations

import drjit as dr

from .core import EPS, Float, FurParams, LAYER_TZ_MIN, TINY, Vector, hair_sine, layer_taper


def normal_curvature(v: Vector, k: tuple[Float, Float, Float]) -> Float:
    """The skin's curvature along the direction of v's tangential part: k = (k_xx, k_xy,
    k_yy), the shape operator in the shading frame (> 0 where the skin is convex);
    along N, where that direction is undefined, the mean curvature."""
    q = v.x * v.x + v.y * v.y
    ok = q > EPS * EPS
    kn = (k[0] * v.x * v.x + 2.0 * k[1] * v.x * v.y + k[2] * v.y * v.y) / dr.select(ok, q, 1.0)
    return dr.select(ok, kn, 0.5 * (k[0] + k[2]))


# Gauss-Legendre on [0, 1] for the path from the skin over curved skin: 6 points in
# sqrt(s) keep it within 2e-4 of the 3D geometry (tests/test_curvature.py)
CURVED_NODES = ((0.03376524289842403, 0.08566224618958514),
                (0.16939530676686776, 0.18038078652406936),
                (0.38069040695840156, 0.23395696728634552),
                (0.6193095930415985, 0.23395696728634552),
                (0.8306046932331322, 0.18038078652406936),
                (0.9662347571015759, 0.08566224618958514))


def rise(c: Float, kappa: Float, d: Float) -> Float:
    """How far a straight line from the skin at cos c to N climbs: the distance along
    it at which it is d above skin whose normal section has curvature kappa >= 0
    (d (2 + kappa d) / (c + sqrt(c^2 + kappa d (2 + kappa d))); d / c on flat skin)."""
    kd = kappa * d
    return d * (2.0 + kd) / (c + dr.sqrt(c * c + kd * (2.0 + kd)))


def height(c: Float, kappa: Float, s: Float) -> Float:
    """The height above that skin after a distance s along the line (inverse of rise)."""
    ks = kappa * s
    return s * (2.0 * c + ks) / (dr.sqrt(dr.square(1.0 + ks * c) + ks * ks * (1.0 - c * c))
                                 + 1.0)


def hair_field_spread(divergence: Float, along: Float) -> Float:
    """The density of the hairs a distance ``along`` from their roots over a skin
    point, as a share of the roots' own: max(1 - delta along, 0), delta = div T_t, the
    surface divergence of the tangential part of the hair direction at the point
    (docs/MODEL.md, "The hair field's divergence"). Such a hair grew from a root about
    ``along T_t`` behind the point; the roots of the hairs that reach a patch there
    covered 1 - delta along of its area, to first order, and exactly in a radial
    field (roots at radius r - along |T_t| for a patch at radius r)."""
    return dr.maximum(1.0 - divergence * along, 0.0)


def curved_path(v: Vector, p: FurParams) -> tuple[Float, list[tuple[Float, Float]]]:
    """x(V) over curved skin: the expected number of hairs that the straight path from the
    skin along V meets before it leaves the layer (docs/MODEL.md, "Curved skin").

    Each normal section is taken as a circle of its normal curvature (<= 0 as flat).
    A straight hair of length l at elevation T_z (at least z_min) climbs away from
    convex skin: at distance t along it its height is height(T_z, kappa_T, t) and it
    stands at sin e = (T_z + kappa_T t) / (1 + kappa_T z) to the normal under it; the
    layer's top is its tip's height. The path leaves it after rise(V.z, kappa_V, top).
    Along the path, at height z, the hairs there are at t = rise(T_z, kappa_T, z) and
    the extinction is D A_h / l |V' x T'| / sin e times their taper and their thinning
    with height (1 / (1 + 2 H z + K z^2): H, K the mean and Gaussian curvature), V'
    the path's direction in the frame of the skin under it (turned by the angle the
    normal turns), T' the hair there; Gauss-Legendre in sqrt(s). Where ``p``
    carries the hair field's divergence (``p.divergence``, delta = div T_t in 1 / scene
    units) the hairs there grew from roots behind the path, which they left spreading
    apart (delta > 0) or drawing together (delta < 0): times :func:`hair_field_spread`.
    On flat skin without divergence this is exactly D A_h g(V). ``p`` holds density,
    hair_area, length, radius_base, radius_tip, tangent and curvature = (k_xx, k_xy,
    k_yy), and may hold divergence.

    Returns (kappa, nodes): the skin's normal curvature along V (>= 0) and the
    quadrature's nodes as (s, dx) pairs, s the distance along the path and dx its share
    of x(V) (:func:`curved_coverage` sums them; the hybrid weighs the roots under the
    path with them, fakefur_mi.hybrid)."""
    k = p.curvature
    assert k is not None, 'over curved skin only (p.curvature)'
    t = p.tangent
    c = dr.maximum(v.z, TINY)
    tz = dr.maximum(t.z, LAYER_TZ_MIN)
    kappa = dr.maximum(normal_curvature(v, k), 0.0)
    kappa_t = dr.maximum(normal_curvature(t, k), 0.0)
    top = height(tz, kappa_t, p.length)
    s_exit = rise(c, kappa, top)
    q = v.x * v.x + v.y * v.y
    sin_v = dr.sqrt(q)
    ok = q > EPS * EPS
    inv = dr.rsqrt(dr.select(ok, q, 1.0))
    axis = type(v)(dr.select(ok, -v.y * inv, 1.0), dr.select(ok, v.x * inv, 0.0), 0.0)
    qt = t.x * t.x + t.y * t.y
    ok_t = qt > EPS * EPS
    inv_t = dr.rsqrt(dr.select(ok_t, qt, 1.0))
    mean = 0.5 * (k[0] + k[2])
    gauss = k[0] * k[2] - k[1] * k[1]
    divergence = p.divergence
    sigma0 = p.density * p.hair_area / p.length
    nodes = []
    for f, w in CURVED_NODES:
        # s = s_exit f^2: hair lying near the skin climbs as sqrt(z) over curved skin,
        # which this makes smooth (and on flat skin the rule stays exact)
        s = f * f * s_exit
        w = 2.0 * f * w
        ks = kappa * s
        root = dr.sqrt(dr.square(1.0 + ks * c) + ks * ks * (1.0 - c * c))
        z = s * (2.0 * c + ks) / (root + 1.0)  # the path's height above the skin
        # the normal under the path has turned by beta towards V: V in that frame
        cos_b, sin_b = (1.0 + ks * c) / root, -ks * sin_v / root
        v_b = v * cos_b + dr.cross(axis, v) * sin_b + axis * (dr.dot(axis, v) * (1.0 - cos_b))
        # the hairs at that height: how far along them, and how steep they stand there
        along = dr.minimum(rise(tz, kappa_t, z), p.length)
        climb = kappa_t * along / (1.0 + kappa_t * z)
        sin_e = dr.clip(tz / (1.0 + kappa_t * z) + climb, tz, 1.0)  # as z_min clamps T_z
        sin_d = dr.clip(t.z / (1.0 + kappa_t * z) + climb, -1.0, 1.0)  # its direction
        cos_e = dr.sqrt(dr.maximum(1.0 - sin_d * sin_d, 0.0))
        t_e = type(v)(dr.select(ok_t, t.x * inv_t * cos_e, 0.0),
                      dr.select(ok_t, t.y * inv_t * cos_e, 0.0), dr.select(ok_t, sin_d, 1.0))
        thin = 1.0 / dr.maximum(1.0 + 2.0 * mean * z + gauss * z * z, 1e-3)
        taper = layer_taper(p.radius_base, p.radius_tip, along / dr.maximum(p.length, TINY))
        if divergence is not None:  # the hair field spreads or gathers its hairs
            thin = thin * hair_field_spread(divergence, along)
        nodes.append((s, sigma0 * s_exit * w
                      * (hair_sine(v_b, t_e, p.spread) / sin_e * taper * thin)))
    return kappa, nodes


def curved_coverage(v: Vector, p: FurParams) -> Float:
    """x(V) over curved skin: the expected number of hairs that the straight path from the
    skin along V meets before it leaves the layer (docs/MODEL.md, "Curved skin";
    :func:`curved_path` has the geometry and its quadrature)."""
    _, nodes = curved_path(v, p)
    x = nodes[0][1]
    for _, dx in nodes[1:]:
        x = x + dx
    return x


def hair_curvature(p: FurParams) -> Float:
    """kappa_t of the coat ``p``: the skin's normal curvature along its hair, >= 0 (0
    where ``p`` has no curvature: flat skin)."""
    k = p.curvature
    if k is None:
        return 0.0 * p.length  # type: ignore[operator]  # p.length is given with k
    return dr.maximum(normal_curvature(p.tangent, k), 0.0)
