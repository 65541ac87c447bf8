"""Goldman's fake fur model (MODEL.md) as plain functions on Dr.Jit arrays.

Every function here takes and returns Dr.Jit values of any backend (scalar,
LLVM, CUDA, with or without AD) and uses no Mitsuba state, so the ``fakefur``
BSDF, the strand shading and the tests' numpy twin can be read against it line
by line. Vectors are in the local shading frame, ``N = (0, 0, 1)``; ``E`` points
to the viewer and ``L`` to the light.

The formulas are written so that they stay finite in float32 on the hard cases
(grazing angles, ``T`` parallel to ``E``, ``L`` or ``N``, huge densities and
exponents): sines come from cross products, ``1 - (1 - y)^n`` goes through
``log1p`` / ``expm1``, and ``B(p)`` through ``lgamma`` or its asymptotic series.
Inputs to ``log``, ``sqrt`` and divisions are clamped *before* the operation,
so that the branch ``dr.select`` discards cannot leak NaN into gradients.
"""

import math

import drjit as dr

INV_PI = 1.0 / math.pi
TWO_OVER_PI2 = 2.0 / (math.pi * math.pi)
SQRT_PI = math.sqrt(math.pi)

# Below this |cross| or z, a quantity is treated as zero (float32 safe).
EPS = 1e-7
# Smallest positive divisor used for V.z; keeps D A_h |V x T| / V.z finite.
TINY = 1e-20
# Where log1p / expm1 switch from their Taylor series to log / exp.
SERIES_CUT = 1e-2
# B(p) switches from lgamma to its asymptotic series at this exponent.
BETA_SERIES_P = 16.0


# -- numerics ----------------------------------------------------------------

def log1p(y):
    """log(1 + y) for y > -1, accurate for small |y| (5-term series there)."""
    small = dr.abs(y) < SERIES_CUT
    ys = dr.select(small, y, 0.0)
    series = ys * (1.0 - ys * (0.5 - ys * (1.0 / 3.0 - ys * (0.25 - ys * 0.2))))
    yl = dr.select(small, 1.0, y)
    return dr.select(small, series, dr.log(dr.maximum(1.0 + yl, TINY)))


def expm1(z):
    """exp(z) - 1 for z <= 0 (any finite z), accurate for small |z|."""
    small = dr.abs(z) < SERIES_CUT
    zs = dr.select(small, z, 0.0)
    series = zs * (1.0 + zs * (0.5 + zs * (1.0 / 6.0 + zs * (1.0 / 24.0 + zs / 120.0))))
    zl = dr.select(small, 0.0, dr.minimum(z, 80.0))
    return dr.select(small, series, dr.exp(zl) - 1.0)


def smoothstep(a, b, x):
    """Hermite step from 0 at x = a to 1 at x = b; a hard step at a where b <= a."""
    wide = b > a
    t = dr.clip((x - a) / dr.select(wide, b - a, 1.0), 0.0, 1.0)
    return dr.select(wide, t * t * (3.0 - 2.0 * t), dr.select(x >= a, 1.0, 0.0))


def cos_power_integral(p):
    """B(p) = integral of cos^p over [-pi/2, pi/2] = sqrt(pi) G((p+1)/2) / G(p/2+1).

    lgamma below ``BETA_SERIES_P``; above it the float32 difference of two large
    lgammas loses digits, so use the series of G(z+1/2)/G(z+1), z = p/2.
    """
    low = p < BETA_SERIES_P
    pl = dr.select(low, dr.maximum(p, 0.0), 0.0)
    b_low = SQRT_PI * dr.exp(dr.lgamma(0.5 * pl + 0.5) - dr.lgamma(0.5 * pl + 1.0))
    z = dr.select(low, BETA_SERIES_P, p) * 0.5
    iz = 1.0 / z
    series = 1.0 + iz * (-1.0 / 8.0 + iz * (1.0 / 128.0 + iz * (5.0 / 1024.0
             + iz * (-21.0 / 32768.0))))
    b_high = SQRT_PI * dr.rsqrt(z) * series
    return dr.select(low, b_low, b_high)


# -- the reference hair (step 1) ---------------------------------------------

def hair_area(length, radius_base, radius_tip):
    """A_h = l (r_b + r_t): the side-on silhouette of a tapered hair of radii r."""
    return length * (radius_base + radius_tip)


def reference_tangent(t):
    """T = normalize(t), or N = (0, 0, 1) where |t| ~ 0."""
    n2 = dr.squared_norm(t)
    ok = n2 > EPS * EPS
    tn = t * dr.rsqrt(dr.select(ok, n2, 1.0))
    vec = type(t)
    return dr.select(ok, tn, vec(0.0, 0.0, 1.0))


def comb_tangent(c, lift_degrees):
    """The hair combed along c (local frame), lifted out of the skin by lift_degrees.

    c is projected into the skin (its z dropped) and normalised to t; the hair is
    cos(lift) t + sin(lift) N. Where c is (nearly) normal to the skin the projection
    says no direction: there the hair stands along N.
    """
    vec = type(c)
    n2 = c.x * c.x + c.y * c.y
    ok = n2 > EPS * EPS
    inv = dr.rsqrt(dr.select(ok, n2, 1.0))
    s, co = dr.sincos(lift_degrees * (math.pi / 180.0))
    return dr.select(ok, vec(c.x * inv * co, c.y * inv * co, s), vec(0.0, 0.0, 1.0))


# -- opacity -----------------------------------------------------------------

def coverage(v, t, density, area):
    """x(V) = D A_h g(V), g(V) = |V x T| / V.z (finite: V.z clamped at TINY)."""
    return density * area * dr.norm(dr.cross(v, t)) / dr.maximum(v.z, TINY)


def opacity(x, hair_count):
    """alpha = 1 - (1 - x/n)^n (n >= 1, base clamped to [0, 1]); 1 - e^-x (n = 0)."""
    finite = hair_count >= 1.0
    n = dr.select(finite, hair_count, 1.0)
    y = dr.minimum(x / n, 1.0 - 6e-8)
    z = dr.select(finite, n * log1p(-y), -x)
    return -expm1(z)


def opacity_from(v, t, density, area, hair_count):
    """alpha(V) of MODEL.md; 1 for V.z <= 0 (the grazing limit) unless x = 0."""
    return opacity(coverage(v, t, density, area), hair_count)


def fur_coverage(v, p):
    """x(V) of the coat ``p``: over flat skin (MODEL.md), or over curved skin where
    ``p`` carries the skin's curvature (:func:`curved_coverage`)."""
    if getattr(p, 'curvature', None) is None:
        return coverage(v, p.tangent, p.density, p.hair_area)
    return curved_coverage(v, p)


def fur_opacity(v, p):
    """alpha(V) of the coat ``p`` (:func:`fur_coverage`)."""
    return opacity(fur_coverage(v, p), p.hair_count)


class Share:
    """The fake fur's share of a coat split with strands (fakefur_mi.lod): ``fake(v)``
    its density along the path from the skin along v, ``density`` the full coat's."""

    def __init__(self, fake, density):
        self.fake, self.density = fake, density


def with_density(p, density):
    """A copy of the coat ``p`` with another density."""
    q = FurParams()
    q.__dict__.update(p.__dict__)
    q.density = density
    return q


# the least strand transmittance that a split coat's fake hair makes up for
STRAND_SHADOW_MIN = 0.1


def split_shadow(e, l, p):
    """(p along E, p along L, the reference hair's shadow) of a coat split with
    strands (p.lod, a :class:`Share`): the fake fur takes its own share of the density
    along each path; the strands' shadow reaches the skin point through the
    integrator's shadow ray, exp(-x_s(L)) in expectation (x_s = x(L) - x_fake(L)),
    while Goldman's hair is in the layer and sees 1 - s alpha(L) of the full coat: so
    the hair's shadow is that over exp(-x_s(L)) (at least STRAND_SHADOW_MIN)."""
    p_e = with_density(p, p.lod.fake(e))
    p_l = with_density(p, p.lod.fake(l))
    x_full = fur_coverage(l, with_density(p, p.lod.density))
    x_fake = fur_coverage(l, p_l)
    strands = dr.maximum(dr.exp(-dr.maximum(x_full - x_fake, 0.0)), STRAND_SHADOW_MIN)
    return p_e, p_l, hair_shadow(p.shadow, opacity(x_full, p.hair_count)) / strands


def normal_curvature(v, k):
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


def rise(c, kappa, d):
    """How far a straight line from the skin at cos c to N climbs: the distance along
    it at which it is d above skin whose normal section has curvature kappa >= 0
    (d (2 + kappa d) / (c + sqrt(c^2 + kappa d (2 + kappa d))); d / c on flat skin)."""
    kd = kappa * d
    return d * (2.0 + kd) / (c + dr.sqrt(c * c + kd * (2.0 + kd)))


def height(c, kappa, s):
    """The height above that skin after a distance s along the line (inverse of rise)."""
    ks = kappa * s
    return s * (2.0 * c + ks) / (dr.sqrt(dr.square(1.0 + ks * c) + ks * ks * (1.0 - c * c))
                                 + 1.0)


def hair_field_spread(divergence, along):
    """The density of the hairs a distance ``along`` from their roots over a skin
    point, as a share of the roots' own: max(1 - delta along, 0), delta = div T_t, the
    surface divergence of the tangential part of the hair direction at the point
    (docs/MODEL.md, "The hair field's divergence"). Such a hair grew from a root about
    ``along T_t`` behind the point; the roots of the hairs that reach a patch there
    covered 1 - delta along of its area, to first order, and exactly in a radial
    field (roots at radius r - along |T_t| for a patch at radius r)."""
    return dr.maximum(1.0 - divergence * along, 0.0)


def curved_path(v, p):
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
    path with them, fakefur_mi.lod)."""
    k = p.curvature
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
    divergence = getattr(p, 'divergence', None)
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
                      * (dr.norm(dr.cross(v_b, t_e)) / sin_e * taper * thin)))
    return kappa, nodes


def curved_coverage(v, p):
    """x(V) over curved skin: the expected number of hairs that the straight path from the
    skin along V meets before it leaves the layer (docs/MODEL.md, "Curved skin";
    :func:`curved_path` has the geometry and its quadrature)."""
    _, nodes = curved_path(v, p)
    x = nodes[0][1]
    for _, dx in nodes[1:]:
        x = x + dx
    return x




# -- reflectance of the reference hair (step 2b) -----------------------------

class HairGeometry:
    """The angles between T, L and E that the reflectance needs.

    c_tl = T.L, c_te = T.E, s_tl = |T x L|, s_te = |T x E|,
    kappa = cos of the angle between T x L and T x E (0 where undefined),
    cone = cos of the angle from E to the mirror cone of L.
    """

    def __init__(self, t, l, e):
        txl = dr.cross(t, l)
        txe = dr.cross(t, e)
        self.c_tl = dr.dot(t, l)
        self.c_te = dr.dot(t, e)
        self.s_tl = dr.norm(txl)
        self.s_te = dr.norm(txe)
        ss = self.s_tl * self.s_te
        ok = ss > EPS * EPS
        self.kappa = dr.select(ok, dr.clip(dr.dot(txl, txe) / dr.select(ok, ss, 1.0),
                                           -1.0, 1.0), 0.0)
        self.cone = dr.clip(ss - self.c_tl * self.c_te, -1.0, 1.0)


def f_dir(kappa, rho_r, rho_t):
    """Back (kappa = 1) versus forward (kappa = -1) scattering weight."""
    return (1.0 + kappa) * 0.5 * rho_r + (1.0 - kappa) * 0.5 * rho_t


def f_surface(l_z, d, w_min, w_max):
    """1 + d (smoothstep(w_min, w_max, L.z) - 1): hair darkening on the shadowed side."""
    return 1.0 + d * (smoothstep(w_min, w_max, l_z) - 1.0)


def psi_diffuse(kd, hair_color, s_tl):
    """Kajiya-Kay diffuse K_d C_h |T x L| 2/pi^2 (hemispherical albedo K_d C_h)."""
    return hair_color * (kd * s_tl * TWO_OVER_PI2)


def cone_lobe(cone, p):
    """max(0, cone)^p / (2 pi B(p)): the highlight's longitudinal profile, normalised.

    Zero where cone <= 0 also for p = 0, matching B(p)'s domain [-pi/2, pi/2].
    """
    pos = cone > 0.0
    c = dr.select(pos, cone, 1.0)
    lobe = dr.exp(p * dr.log(c))
    return dr.select(pos, lobe, 0.0) / (2.0 * math.pi * cos_power_integral(p))


def psi_specular(ks, specular_color, cone, p):
    """K_s C_p max(0, cone)^p / (2 pi B(p))."""
    return specular_color * (ks * cone_lobe(cone, p))


# -- the fibre-normalised reference hair (strands; docs/MODEL.md) --------------

# I0's series holds to float32 precision below this argument; above it the
# asymptotic expansion of log I0 does.
I0_SERIES_MAX = 12.0
I0_TERMS = 16
LOG_2PI = math.log(2.0 * math.pi)


def bessel_i0(x):
    """I_0(x), the modified Bessel function, by its series (x <= I0_SERIES_MAX)."""
    q = 0.25 * x * x
    term = x * 0.0 + 1.0
    total = term
    for k in range(1, I0_TERMS):
        term = term * q / float(k * k)
        total = total + term
    return total


def log_bessel_i0_scaled(x):
    """log I_0(x) - x for x >= 0: the series below I0_SERIES_MAX, above it the
    asymptotic expansion -log(2 pi x)/2 + log(1 + 1/(8x) + 9/(128x^2) + 225/(3072x^3))
    (relative error < 1e-5 at x = 12)."""
    big = x > I0_SERIES_MAX
    xs = dr.select(big, 0.0, x)
    xb = dr.select(big, x, I0_SERIES_MAX)
    u = 1.0 / xb
    asym = -0.5 * (LOG_2PI + dr.log(xb)) + log1p(u * (0.125 + u * (9.0 / 128.0 +
                                                                     u * (225.0 / 3072.0))))
    return dr.select(big, asym, dr.log(bessel_i0(xs)) - xs)


def fibre_variance(p):
    """v = 1/p: the longitudinal variance of a cos^p lobe (cos^p x ~ exp(-p x^2 / 2)),
    kept in [1e-4, 1e4] (p = 0: a uniform lobe)."""
    return 1.0 / dr.clip(p, 1e-4, 1e4)


def longitudinal_lobe(c_te, s_te, c_tl, s_tl, v):
    """d'Eon et al. (2011)'s M_v(theta_E, theta_L), sin theta = T.V, cos theta = |T x V|:

        M = exp(-sin_E sin_L / v) I_0(cos_E cos_L / v) / (2 v sinh(1/v))

    integral of M cos theta_L d theta_L over [-pi/2, pi/2] = 1 for every theta_E; it
    peaks on the mirror cone (theta_L = -theta_E). Evaluated as one exponential of
    log terms where v is small, so that nothing overflows at p = 1e4."""
    a = s_te * s_tl / v
    b = c_te * c_tl / v
    small = v <= 0.1
    # 1/(2 v sinh(1/v)) = exp(-1/v) / (v (1 - exp(-2/v))); a - b - 1/v = (cone - 1)/v,
    # taken as one difference so that the large a, b and 1/v do not cancel in float32
    vs = dr.select(small, v, 0.1)
    cone = s_te * s_tl - c_te * c_tl
    log_m = ((cone - 1.0) / vs + log_bessel_i0_scaled(dr.select(small, a, 0.0))
             - dr.log(vs) - dr.log(1.0 - dr.exp(-2.0 / vs)))
    vb = dr.select(small, 1.0, v)
    ab = dr.select(small, 0.0, a)
    bb = dr.select(small, 0.0, b)
    m_big = dr.exp(-bb) * bessel_i0(dr.minimum(ab, I0_SERIES_MAX)) / (
        2.0 * vb * dr.sinh(1.0 / vb))
    return dr.select(small, dr.exp(dr.minimum(log_m, 80.0)), m_big)


def psi_fibre(kd, hair_color, ks, specular_color, p, geo):
    """The reference hair as a fibre that scatters into the whole sphere (no cosine):
    its integral over all L is K_d C_h + K_s C_p for every E (times f_dir <= 1)."""
    diffuse = kd * hair_color * geo.s_tl * (INV_PI * INV_PI)
    m = longitudinal_lobe(geo.c_te, geo.s_te, geo.c_tl, geo.s_tl, fibre_variance(p))
    specular = ks * specular_color * m * (0.5 * INV_PI)
    return diffuse, specular



def sample_longitudinal(c_te, s_te, v, u1, u2):
    """(sin theta_L, cos theta_L) drawn exactly from M_v(theta_E, .) cos theta_L: a
    von Mises-Fisher direction of concentration 1/v about the mirror direction, of
    which M is the longitude's density (d'Eon et al. 2011; pbrt-v4's sampling)."""
    x = dr.maximum(u1 + (1.0 - u1) * dr.exp(-2.0 / v), 1e-7)
    cos_t = dr.maximum(1.0 + v * dr.log(x), -1.0)
    sin_t = dr.sqrt(dr.maximum(1.0 - cos_t * cos_t, 0.0))
    sin_l = dr.clip(-cos_t * c_te + sin_t * dr.cos(2.0 * math.pi * u2) * s_te, -1.0, 1.0)
    return sin_l, dr.sqrt(dr.maximum(1.0 - sin_l * sin_l, 0.0))


def fibre_specular_probability(kd, hair_color, ks, specular_color):
    """Probability of sampling the fibre's highlight lobe rather than the uniform sphere:
    the lobes' albedos, K_s C_p and K_d C_h (colour means)."""
    w_s = ks * dr.mean(specular_color)
    total = w_s + kd * dr.mean(hair_color)
    return dr.select(total > 0.0, w_s / dr.select(total > 0.0, total, 1.0), 0.5)


def fibre_pdf(geo, p, p_spec):
    """Density of ``sample_fibre``: (1 - p_spec) / (4 pi) + p_spec M_v / (2 pi)."""
    m = longitudinal_lobe(geo.c_te, geo.s_te, geo.c_tl, geo.s_tl, fibre_variance(p))
    return (1.0 - p_spec) * (0.25 * INV_PI) + p_spec * m * (0.5 * INV_PI)


def sample_fibre(e, t, p, p_spec, sample1, sample2):
    """L from the fibre's mixture: the highlight's longitude exactly (sample2) and a
    uniform azimuth about T (sample1, rescaled), or a uniform direction on the sphere.
    Returns (L, glossy)."""
    vec = type(e)
    glossy = sample1 < p_spec
    u = dr.select(glossy, sample1 / dr.select(glossy, p_spec, 1.0), 0.0)
    c_te = dr.dot(t, e)
    s_te = dr.norm(dr.cross(t, e))
    sin_l, cos_l = sample_longitudinal(c_te, s_te, fibre_variance(p), sample2.x, sample2.y)
    a, b = coordinate_system(t)
    sp, cp = dr.sincos(2.0 * math.pi * u)
    l_lobe = t * sin_l + (a * cp + b * sp) * cos_l
    z = 1.0 - 2.0 * sample2.x
    r = dr.sqrt(dr.maximum(1.0 - z * z, 0.0))
    su, cu = dr.sincos(2.0 * math.pi * sample2.y)
    l_sphere = vec(r * cu, r * su, z)
    return dr.select(glossy, l_lobe, l_sphere), glossy

# -- shadows and the blend (steps 2a, 2c-2e) ---------------------------------

def hair_shadow(shadow, alpha_l):
    """1 - s alpha(L): the light that reaches the reference hair."""
    return 1.0 - shadow * alpha_l


def lambda_skin(kd_skin, skin_color, alpha_l, l_z):
    """(1 - alpha(L)) K_skin C_s L.z / pi: Lambertian skin under the hair's shadow."""
    return skin_color * ((1.0 - alpha_l) * kd_skin * dr.maximum(l_z, 0.0) * INV_PI)


def blend(alpha_e, hair, skin):
    """alpha(E) lambda_hair + (1 - alpha(E)) lambda_skin."""
    return hair * alpha_e + skin * (1.0 - alpha_e)


# -- sampling the highlight ---------------------------------------------------

def horizon_arc(c_tl, s_tl, t_z):
    """phi_max in [0, pi]: on the cone of directions L with T.L = c_tl (|T x L| = s_tl),
    L.z = mu + rho cos(phi) with mu = c_tl T.z, rho = s_tl sqrt(1 - T.z^2) (phi about T,
    from the skin normal's side), so the cone is above the skin for |phi| < phi_max."""
    mu = c_tl * t_z
    rho = s_tl * dr.sqrt(dr.maximum(1.0 - t_z * t_z, 0.0))
    flat = rho <= EPS
    cos_max = dr.select(flat, dr.select(mu > 0.0, -1.0, 1.0),
                        dr.clip(-mu / dr.select(flat, 1.0, rho), -1.0, 1.0))
    return dr.acos(cos_max)


def sample_cone(e, t, p, u_r, u_a, u_phi):
    """Sample L around the mirror cone of E: offset beta ~ cos^p, azimuth uniform over
    the part of the cone above the skin.

    beta is drawn exactly from cos^p on [-pi/2, pi/2] by Ulrich's method: with
    u_r, u_a uniform, sin(beta) = sqrt(1 - u_r^(2/p)) cos(2 pi u_a). The hair
    angle of L is theta_L = pi - theta_E - beta; samples with theta_L outside
    [0, pi], or whose cone lies wholly below the skin, are invalid (the returned flag
    is False). The azimuth about T is uniform in (-phi_max, phi_max)
    (:func:`horizon_arc`), measured from the skin normal's side of T, so that no
    sample is spent below the skin (where the BSDF is zero). Returns (L, valid).
    """
    c_te = dr.dot(t, e)
    s_te = dr.norm(dr.cross(t, e))
    # 1 - u^(2/p) = -expm1(2 ln u / p); p = 0 gives the arcsine law of u = sin(beta).
    z = 2.0 * dr.log(dr.maximum(u_r, TINY)) / dr.maximum(p, TINY)
    r2 = dr.clip(-expm1(dr.maximum(z, -1e30)), 0.0, 1.0)
    s_b = dr.sqrt(r2) * dr.cos(2.0 * math.pi * u_a)
    c_b = dr.sqrt(dr.maximum(1.0 - s_b * s_b, 0.0))
    # theta_L = pi - (theta_E + beta)
    c_l = s_te * s_b - c_te * c_b
    s_l = s_te * c_b + c_te * s_b
    phi_max = horizon_arc(c_l, dr.abs(s_l), t.z)
    valid = (s_l >= 0.0) & (phi_max > 0.0)
    s_phi, c_phi = dr.sincos(phi_max * (2.0 * u_phi - 1.0))
    # n: the skin normal's direction about T (any unit vector normal to T where T = N)
    vec = type(t)
    n = vec(-t.z * t.x, -t.z * t.y, 1.0 - t.z * t.z)
    n2 = dr.squared_norm(n)
    a, _ = coordinate_system(t)
    n = dr.select(n2 > EPS * EPS, n * dr.rsqrt(dr.select(n2 > EPS * EPS, n2, 1.0)), a)
    b = dr.cross(t, n)
    l = t * c_l + (n * c_phi + b * s_phi) * s_l
    return l, valid


def cone_pdf(geo, p, t_z):
    """Solid-angle density of ``sample_cone``: cos^p(beta) / (2 phi_max B(p) |T x L|)
    above the skin, phi_max the cone's arc there (:func:`horizon_arc`)."""
    phi_max = horizon_arc(geo.c_tl, geo.s_tl, t_z)
    arc = math.pi / dr.maximum(phi_max, EPS)
    return dr.select(phi_max > 0.0, cone_lobe(geo.cone, p) * arc, 0.0) / dr.maximum(
        geo.s_tl, EPS)


def coordinate_system(n):
    """Two unit vectors orthogonal to unit n and to each other (Duff et al. 2017)."""
    sign = dr.select(n.z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    vec = type(n)
    return (vec(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
            vec(b, sign + n.y * n.y * a, -n.y))


# -- the whole BSDF -------------------------------------------------------------

class FurParams:
    """The model's parameters at a point: a plain namespace of Dr.Jit values.

    Fields: hair_color, skin_color, specular_color (spectra); kd, ks, exponent,
    kd_skin, density, hair_area, hair_count, shadow, reflect, transmit,
    surface_attenuation, surface_cos_min, surface_cos_max (floats); tangent
    (the unit reference tangent T in the local frame).
    """


def eval_lobes(e, l, p):
    """(diffuse, glossy) parts of eval(E, L) = BSDF * cos, for E.z, L.z > 0.

    diffuse = alpha(E) (1 - s alpha(L)) f_dir f_surf psi_d + (1 - alpha(E)) lambda_skin
              [+ multiple_scattering(E, L), where p.multiple_scattering]
    glossy  = alpha(E) (1 - s alpha(L)) f_dir f_surf psi_s
    """
    t = p.tangent
    if getattr(p, 'lod', None) is None:
        p_e = p
        alpha_l = fur_opacity(l, p)
        shadow = hair_shadow(p.shadow, alpha_l)
    else:  # split with strands (fakefur_mi.lod)
        p_e, p_l, shadow = split_shadow(e, l, p)
        alpha_l = fur_opacity(l, p_l)
    alpha_e = fur_opacity(e, p_e)
    geo = HairGeometry(t, l, e)
    hair = (alpha_e * shadow
            * f_dir(geo.kappa, p.reflect, p.transmit)
            * f_surface(l.z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max))
    diffuse = (psi_diffuse(p.kd, p.hair_color, geo.s_tl) * hair
               + lambda_skin(p.kd_skin, p.skin_color, alpha_l, l.z) * (1.0 - alpha_e))
    glossy = psi_specular(p.ks, p.specular_color, geo.cone, p.exponent) * hair
    if getattr(p, 'multiple_scattering', False):
        diffuse = diffuse + multiple_scattering(e, l, p_e, alpha_e)
    return diffuse, glossy


# -- multiple scattering (docs/MODEL.md, "Multiple scattering") -----------------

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
# The highlight's longitudinal offset: sin(beta) = node / sqrt(p + 2), weights (the
# 4-point Gauss-Hermite rule: sin(beta) has variance 1 / (p + 2) under cos^p).
MS_BETA = ((-2.33441422, 0.04587585), (-0.74196378, 0.45412415),
           (0.74196378, 0.45412415), (2.33441422, 0.04587585))
# The cone's azimuth above the horizon: 3-point Gauss-Legendre on [0, phi_max].
MS_PHI = ((-0.7745966692414834, 0.5555555555555556), (0.0, 0.8888888888888888),
          (0.7745966692414834, 0.5555555555555556))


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
    for (qx, qy, qz), wq in MS_QUADRATURE:
        q = type(t)(qx, qy, qz)
        s_tl = dr.norm(dr.cross(t, q))
        a = opacity(x0 * s_tl / qz, p.hair_count)
        s_acc = s_acc + (wq * qz) * a
        h_acc = h_acc + wq * (1.0 - p.shadow * a) * s_tl * f_surface(
            qz, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max)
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
    sigma = dr.rsqrt(p.exponent + 2.0)
    total = 0.0
    for node, wb in MS_BETA:
        s_b = dr.clip(node * sigma, -1.0, 1.0)
        c_b = dr.sqrt(dr.maximum(1.0 - s_b * s_b, 1e-12))
        # theta_L = pi - theta_V - beta
        c_l = s_tv * s_b - c_tv * c_b
        s_l = dr.maximum(s_tv * c_b + c_tv * s_b, 0.0)
        mu = c_l * t.z                     # the cone's L.z = mu + rho cos(phi)
        rho = s_l * r_t
        wide = rho > EPS
        # acos clamped inside (-1, 1), so that its derivative stays finite
        cos_max = dr.clip(-mu / dr.select(wide, rho, 1.0), -1.0 + 1e-6, 1.0 - 1e-6)
        phi_max = dr.select(wide, dr.acos(cos_max), dr.select(mu > 0.0, math.pi, 0.0))
        arc = 0.0
        for node_p, wp in MS_PHI:
            z = dr.maximum(mu + rho * dr.cos(phi_max * (0.5 + 0.5 * node_p)), EPS)
            a = opacity(x0 * s_l / z, p.hair_count)
            arc = arc + (0.5 * wp) * (1.0 - p.shadow * a) * f_surface(
                z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max)
        total = total + wb * s_l * (phi_max / math.pi) * arc
    return ks_w * total


def multiple_scattering(e, l, p, alpha_e):
    """The light the single-scattering model loses, back as multiply scattered light:
    (1 - E(E)) C_ms L.z / pi (:func:`multiple_scattering_albedo` times L.z / pi)."""
    return multiple_scattering_albedo(e, p, alpha_e) * (dr.maximum(l.z, 0.0) * INV_PI)


def multiple_scattering_albedo(e, p, alpha_e):
    """(1 - E(E)) C_ms: the albedo of the multiple-scattering lobe, with E(E) =
    alpha(E) (H_d + H_s(E)) + (1 - alpha(E)) S the white coat's albedo, C_ms = A^2 E_b /
    (1 - A (1 - E_b)) the geometric series of bounces of albedo A inside the coat, E_b
    the chance to leave after one. ``alpha_e`` is alpha(E)."""
    c_ms, s_skin, h_d, h_s = multiple_scattering_series(e, p)
    lost = dr.clip(1.0 - (alpha_e * (h_d + h_s) + (1.0 - alpha_e) * s_skin), 0.0, 1.0)
    return c_ms * lost


def multiple_scattering_series(e, p):
    """(C_ms, S, H_d, H_s(E)): the geometric series of bounces inside the coat that
    colours its multiply scattered light, C_ms = A^2 E_b / (1 - A (1 - E_b)), and the
    white coat's integrals it is made of (:func:`multiple_scattering_albedo`)."""
    kd_w, ks_w = white_weights(p)
    s_skin, h_d, mean_alpha = coat_quadrature(p, kd_w)
    h_s = coat_highlight(e, p, ks_w)
    leave = dr.clip(mean_alpha * (h_d + h_s) + (1.0 - mean_alpha) * s_skin, 0.0, 1.0)
    hair = (p.hair_color * p.kd + p.specular_color * p.ks) * (0.5 * (p.reflect + p.transmit))
    albedo = dr.clip(hair * mean_alpha + p.skin_color * (p.kd_skin * (1.0 - mean_alpha)),
                     0.0, 1.0)
    denom = dr.maximum(1.0 - albedo * (1.0 - leave), 1e-6)
    c_ms = albedo * albedo * leave / denom
    c_ms = dr.select(albedo >= 1.0, 1.0, c_ms)  # white: the series sums to 1 exactly
    return c_ms, s_skin, h_d, h_s


def specular_probability(e, p):
    """Probability of sampling the highlight cone rather than the cosine lobe.

    Proportional to the lobes' albedos (colour means): alpha(E) K_s C_p for the
    highlight, alpha(E) K_d C_h + (1 - alpha(E)) K_skin C_s for the rest; with multiple
    scattering on, each as shadowed (times H_s(E), H_d and S of the coat's quadratures
    with unit weights) and the multiple scattering's albedo (1 - E(E)) C_ms added.
    """
    alpha_e = fur_opacity(e, p)
    w_s = alpha_e * p.ks * dr.mean(p.specular_color)
    w_d = alpha_e * p.kd * dr.mean(p.hair_color)
    w_skin = (1.0 - alpha_e) * p.kd_skin * dr.mean(p.skin_color)
    if getattr(p, 'multiple_scattering', False):
        # the multiple-scattering term has the coat's quadratures at hand (the kernel
        # computes them once): the lobes' albedos as shadowed, and its own
        s_skin, h_d, _ = coat_quadrature(p, 1.0)
        w_s = w_s * coat_highlight(e, p, 1.0)
        w_d = w_d * h_d + w_skin * s_skin + dr.mean(multiple_scattering_albedo(e, p, alpha_e))
    else:
        w_d = w_d + w_skin
    total = w_s + w_d
    return dr.select(total > 0.0, w_s / dr.select(total > 0.0, total, 1.0), 0.0)


def mixture_pdf(e, l, p, p_spec):
    """Density of ``sample_mixture``: (1 - p_spec) L.z / pi + p_spec cone_pdf."""
    geo = HairGeometry(p.tangent, l, e)
    return ((1.0 - p_spec) * dr.maximum(l.z, 0.0) * INV_PI
            + p_spec * cone_pdf(geo, p.exponent, p.tangent.z))


def sample_mixture(e, p, p_spec, sample1, sample2):
    """Draw L from the mixture; sample1 picks the lobe and is reused, rescaled.

    Returns (L, glossy, valid): glossy marks the highlight lobe, valid is False
    for a cone sample whose hair angle falls outside [0, pi].
    """
    glossy = sample1 < p_spec
    u = dr.select(glossy, sample1 / dr.select(glossy, p_spec, 1.0), 0.0)
    l_cone, valid_cone = sample_cone(e, p.tangent, p.exponent, u, sample2.x, sample2.y)
    l_cos = square_to_cosine_hemisphere(sample2)
    l = dr.select(glossy, l_cone, type(l_cone)(*l_cos))
    return l, glossy, dr.select(glossy, valid_cone, True)


def square_to_cosine_hemisphere(u):
    """Cosine-weighted direction on the upper hemisphere (Malley: r = sqrt(u.x))."""
    r = dr.sqrt(u.x)
    s, c = dr.sincos(2.0 * math.pi * u.y)
    return r * c, r * s, dr.sqrt(dr.maximum(1.0 - u.x, 0.0))


# -- the fur layer past the skin (docs/MODEL.md, "The fur layer") ----------------

# Hair that lies in the skin makes a layer l T_z thin and dense; below this T_z the
# layer keeps the height l LAYER_TZ_MIN (and the same crossing count).
LAYER_TZ_MIN = 0.05


def layer_height(length, t_z):
    """h = l max(T_z, z_min): the height of the layer that straight hairs of length l
    along T fill, standing on the skin."""
    return length * dr.maximum(t_z, LAYER_TZ_MIN)


def layer_extinction(w, t, density, area, length):
    """sigma(w) = D A_h |w x T| / h: the expected number of hairs a straight path
    along w meets per unit length in the layer (D/h roots per unit volume, each
    showing A_h |w x T| to the path). Crossing the layer, sigma h / w.z = x(w), the
    coverage of MODEL.md. ``t`` unit; ``w`` and ``t`` in the same frame."""
    return density * area * dr.norm(dr.cross(w, t)) / layer_height(length, t.z)


def layer_taper(radius_base, radius_tip, z):
    """w(z) / w_mean for a hair tapering linearly from r_b at the root to r_t at the
    tip, at the fraction z = height / h of the layer: the share of the mean side-on
    width A_h / l that the hairs show there."""
    mean = 0.5 * (radius_base + radius_tip)
    ok = mean > 0.0
    return dr.select(ok, (radius_base + (radius_tip - radius_base) * z)
                     / dr.select(ok, mean, 1.0), 1.0)


def layer_spread(spread, z):
    """1 / (1 + (S - 1) z): how the hairs thin out with the height fraction z over a
    curved skin, S the ratio of the layer's top area to the skin's under it (1 on flat
    skin; (1 + h/R)^2 over a sphere of radius R)."""
    return 1.0 / dr.maximum(1.0 + (spread - 1.0) * z, 1e-3)


def rotate(v, k, angle):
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


class LayerEnd:
    """The layer at one end of a chord: world-space tangent t and normal n, density,
    hair_area, length, radius_base, radius_tip, spread (S), kappa_t (the skin's normal
    curvature along the hair, 0 on flat skin) and, where the coat has it, divergence
    (the hair field's, :func:`hair_field_spread`)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _chord_turn(a, b):
    """(k, turn, turning): the unit axis n_a x n_b about which the frame turns between
    a chord's ends, the angle, and whether it turns at all."""
    axis = dr.cross(a.n, b.n)
    a2 = dr.squared_norm(axis)
    turning = a2 > EPS * EPS
    k = axis * dr.rsqrt(dr.select(turning, a2, 1.0))
    turn = dr.safe_acos(dr.clip(dr.dot(a.n, b.n), -1.0, 1.0))
    return k, turn, turning


def _mix(a, b, f):
    """The layer's parameters at the fraction f between the ends a and b, interpolated:
    a LayerEnd without n and t."""
    g = 1.0 - f
    names = ('density', 'hair_area', 'length', 'radius_base', 'radius_tip', 'spread',
             'kappa_t')
    if getattr(a, 'divergence', None) is not None:  # the coat gives both ends or neither
        names += ('divergence',)
    return LayerEnd(**{name: getattr(a, name) * g + getattr(b, name) * f for name in names})


def _hairs_at(d, n, t, t_z, z, q, top):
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

    def towards(sin):  # the unit direction at elevation ``sin`` with the roots' azimuth
        return dr.select(lying, n * sin + tan * dr.sqrt(dr.maximum(1.0 - sin * sin, 0.0)),
                         n * dr.sign(t_z))

    t_e = towards(sin_d)
    sigma = (q.density * q.hair_area / q.length * dr.norm(dr.cross(d, t_e)) / sin_e
             * layer_taper(q.radius_base, q.radius_tip, along / dr.maximum(q.length, TINY))
             * layer_spread(q.spread, z / top))
    if getattr(q, 'divergence', None) is not None:  # the hair field's own spreading
        sigma = sigma * hair_field_spread(q.divergence, along)
    return sigma, t_e, towards(t_z)


def _chord_point(d, a, b, distance, turn_, f):
    """The layer on the chord at the fraction f: (n, t, t_z, z, q, top), the normal
    there, the hairs' roots' direction (its azimuth; not unit), their elevation, the
    chord's height above the skin, the parameters there and the layer's top."""
    k, turn, turning = turn_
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


def layer_chord(d, a, b, distance):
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
        hairs.append((met, LayerEnd(**dict(q.__dict__, n=n, t=root, t_e=t_e,
                                           z=dr.clip(z, 0.0, top), top=top))))
    alpha = -expm1(-tau * distance)
    some = alpha > 0.0
    hairs = [(dr.select(some, met / dr.select(some, alpha, 1.0), w), hair)
             for (met, hair), (_, w) in zip(hairs, LAYER_NODES)]
    return tau * distance, hairs


def layer_top(length, t_z, kappa_t):
    """The fur layer's height: the tips of straight hairs of length l at elevation T_z
    (at least z_min) over skin of normal curvature kappa_t >= 0 along them (the flat
    l max(T_z, z_min) where kappa_t = 0)."""
    return height(dr.maximum(t_z, LAYER_TZ_MIN), kappa_t, length)


def hair_curvature(p):
    """kappa_t of the coat ``p``: the skin's normal curvature along its hair, >= 0 (0
    where ``p`` has no curvature: flat skin)."""
    k = getattr(p, 'curvature', None)
    if k is None:
        return 0.0 * p.length
    return dr.maximum(normal_curvature(p.tangent, k), 0.0)


def hair_lobes(p, t, e, l, fibre):
    """(diffuse, glossy) of one reference hair as a fibre (no cosine: the part of a
    phase function), f_dir included: MODEL.md's psi (``fibre`` False) or the
    fibre-normalised hair (True). ``p`` holds kd, ks, exponent, reflect, transmit,
    hair_color, specular_color."""
    geo = HairGeometry(t, l, e)
    fdir = f_dir(geo.kappa, p.reflect, p.transmit)
    if fibre:
        diffuse, glossy = psi_fibre(p.kd, p.hair_color, p.ks, p.specular_color,
                                    p.exponent, geo)
    else:
        diffuse = psi_diffuse(p.kd, p.hair_color, geo.s_tl)
        glossy = psi_specular(p.ks, p.specular_color, geo.cone, p.exponent)
    return diffuse * fdir, glossy * fdir


def _line_over_skin(z, top, kappa, mu):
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


def layer_shadow(l, r, kappa_l, hair_count):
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
        sigma = _hairs_at(l, rotate(n, k, turn), rotate(r.t, k, turn), t_z, z_s, r, top)[0]
        tau += w * sigma
    return dr.select(hit, 0.0, 1.0 - opacity(tau * out, hair_count))


def layer_above(radius_base, radius_tip, z):
    """The share of a hair's side-on area above the height fraction z of the layer,
    for the linear taper of :func:`layer_taper`: int_z^1 w(u) du / w_mean."""
    mean = 0.5 * (radius_base + radius_tip)
    ok = mean > 0.0
    g = 1.0 - z
    above = radius_base * g + 0.5 * (radius_tip - radius_base) * (1.0 - z * z)
    return dr.select(ok, above / dr.select(ok, mean, 1.0), g)


def layer_lost(t, hairs, hair_count, curvature=None):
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
    for (qx, qy, qz), wq in MS_QUADRATURE:
        s_up = dr.norm(dr.cross(t, vec(qx, qy, qz)))
        s_down = dr.norm(dr.cross(t, vec(qx, qy, -qz)))
        up.append((wq * s_up, s_up / qz))
        if curvature is not None:
            kappa = dr.maximum(normal_curvature(vec(qx, qy, -qz), curvature), 0.0)
            down.append((wq * s_down, s_down, -qz, kappa))
        norm = norm + wq * (s_up + s_down)
    # the hair at the chord's mean height (lost is nearly linear in it), with the
    # parameters there
    def mean(f):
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
