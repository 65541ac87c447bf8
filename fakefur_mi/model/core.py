"""Goldman's fake fur model (MODEL.md) as plain functions on Dr.Jit arrays: the core.

Goldman's single-scattering coat alone, as ``docs/MODEL.md`` states it, step by step:
the reference hair, the opacity alpha(V), the hair's two lobes, the shadows and the
blend over a Lambertian skin, and the sampling of the highlight. Every other module
of :mod:`fakefur_mi.model` builds on this one, which imports none of them.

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

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol, TypeAlias

import drjit as dr

# The model's values: Dr.Jit arrays of any backend (the variant's mi.Float, ...) or, in
# Mitsuba's scalar variants, Python floats; the type checker sees them as Any, since
# Dr.Jit's types depend on the variant that is set.
Float: TypeAlias = Any     # a float per lane (mi.Float) or a Python float
Mask: TypeAlias = Any      # a bool per lane (mi.Bool) or a Python bool
Spectrum: TypeAlias = Any  # the variant's colour (mi.UnpolarizedSpectrum) or a float
Vector: TypeAlias = Any    # a 3-vector (mi.Vector3f), in the local shading frame
Point2: TypeAlias = Any    # a 2D sample (mi.Point2f)


INV_PI = 1.0 / math.pi


TWO_OVER_PI2 = 2.0 / (math.pi * math.pi)


INV_PI2 = 1.0 / (math.pi * math.pi)


SQRT_PI = math.sqrt(math.pi)


# Below this |cross| or z, a quantity is treated as zero (float32 safe).
EPS = 1e-7


# Smallest positive divisor used for V.z; keeps D A_h |V x T| / V.z finite.
TINY = 1e-20


# Where log1p / expm1 switch from their Taylor series to log / exp.
SERIES_CUT = 1e-2


# B(p) switches from lgamma to its asymptotic series at this exponent.
BETA_SERIES_P = 16.0




# -- numerics ------------------------------------------------------------------



def log1p(y: Float) -> Float:
    """log(1 + y) for y > -1, accurate for small |y| (5-term series there)."""
    small = dr.abs(y) < SERIES_CUT
    ys = dr.select(small, y, 0.0)
    series = ys * (1.0 - ys * (0.5 - ys * (1.0 / 3.0 - ys * (0.25 - ys * 0.2))))
    yl = dr.select(small, 1.0, y)
    return dr.select(small, series, dr.log(dr.maximum(1.0 + yl, TINY)))


def expm1(z: Float) -> Float:
    """exp(z) - 1 for z <= 0 (any finite z), accurate for small |z|."""
    small = dr.abs(z) < SERIES_CUT
    zs = dr.select(small, z, 0.0)
    series = zs * (1.0 + zs * (0.5 + zs * (1.0 / 6.0 + zs * (1.0 / 24.0 + zs / 120.0))))
    zl = dr.select(small, 0.0, dr.minimum(z, 80.0))
    return dr.select(small, series, dr.exp(zl) - 1.0)


def smoothstep(a: Float, b: Float, x: Float) -> Float:
    """Hermite step from 0 at x = a to 1 at x = b; a hard step at a where b <= a."""
    wide = b > a
    t = dr.clip((x - a) / dr.select(wide, b - a, 1.0), 0.0, 1.0)
    return dr.select(wide, t * t * (3.0 - 2.0 * t), dr.select(x >= a, 1.0, 0.0))


def cos_power_integral(p: Float) -> Float:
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




# -- the reference hair (step 1) -----------------------------------------------



def hair_area(length: Float, radius_base: Float, radius_tip: Float) -> Float:
    """A_h = l (r_b + r_t): the side-on silhouette of a tapered hair of radii r."""
    return length * (radius_base + radius_tip)


def reference_tangent(t: Vector) -> Vector:
    """T = normalize(t), or N = (0, 0, 1) where |t| ~ 0."""
    n2 = dr.squared_norm(t)
    ok = n2 > EPS * EPS
    tn = t * dr.rsqrt(dr.select(ok, n2, 1.0))
    vec = type(t)
    return dr.select(ok, tn, vec(0.0, 0.0, 1.0))


def comb_tangent(c: Vector, lift_degrees: Float) -> Vector:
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


# Hair that lies in the skin makes a layer l T_z thin and dense; below this T_z the
# layer keeps the height l LAYER_TZ_MIN (and the same crossing count).
LAYER_TZ_MIN = 0.05


def layer_taper(radius_base: Float, radius_tip: Float, z: Float) -> Float:
    """w(z) / w_mean for a hair tapering linearly from r_b at the root to r_t at the
    tip, at the fraction z = height / h of the layer: the share of the mean side-on
    width A_h / l that the hairs show there."""
    mean = 0.5 * (radius_base + radius_tip)
    ok = mean > 0.0
    return dr.select(ok, (radius_base + (radius_tip - radius_base) * z)
                     / dr.select(ok, mean, 1.0), 1.0)




# -- opacity (step 2a) ---------------------------------------------------------



def coverage(v: Vector, t: Vector, density: Float, area: Float,
             spread: Optional[Float] = None) -> Float:
    """x(V) = D A_h g(V), g(V) = |V x T| / V.z (finite: V.z clamped at TINY); with a
    spread of the hairs' directions (``spread`` = d, :func:`spread_variance`), |V x T|
    is its mean over them (:func:`hair_sine`)."""
    return density * area * hair_sine(v, t, spread) / dr.maximum(v.z, TINY)


# -- a spread of the hairs' directions about T (docs/MODEL.md, "A spread of hair
#    directions")


# E|X x T'| over the root of its second moment: the Rice ratio of a small-angle
# Gaussian, 1 - A (1 - a d) (1 + b t + c t^2)^-e, t = s^2 / (d (c_x^2)^f), A = 1 -
# sqrt(pi)/2 its limit at X = T; (a, b, c, e, f) fitted to the von Mises-Fisher mean by
# quadrature, within 1.5 % for sigma <= 30 degrees and 0.4 % for sigma <= 20 (MODEL.md)
_RICE = (1.0 - 0.5 * SQRT_PI, 0.73549265, 0.26931737, 0.33654377, 0.45824306, 0.68990052)


def spread_variance(spread_degrees: Float) -> Float:
    """d = 1 - E[(T'.T)^2] = 2 m_1 sigma^2 for hairs T' about the coat's T by a von
    Mises-Fisher law of concentration 1 / sigma^2, sigma = the spread in radians (about
    the standard deviation of a hair's angle from T in any plane through T); m_1 =
    E[T'.T] = coth(1 / sigma^2) - sigma^2. d = 0 for no spread."""
    s2 = dr.square(spread_degrees * (math.pi / 180.0))
    q = dr.exp(-2.0 / dr.maximum(s2, 1e-12))
    m1 = (1.0 + q) / (1.0 - q) - s2
    return 2.0 * m1 * s2


def spread_sine(s: Float, c: Float, d: Float) -> Float:
    """E|X x T'| over the spread d (:func:`spread_variance`) of a direction X at sine s
    and cosine c from T: the root of its second moment s^2 + d (3 c^2 - 1) / 2 (exact
    for the von Mises-Fisher law) times the ratio of the mean to it (``_RICE``; s
    itself where d = 0)."""
    m2 = dr.maximum(s * s + d * (1.5 * c * c - 0.5), 0.0)
    some = d > 0.0
    a0, a, b1, b2, power, tilt = _RICE
    c2 = dr.maximum(c * c, 1e-6)
    t = s * s / (dr.select(some, d, 1.0) * dr.exp(tilt * dr.log(c2)))
    ratio = 1.0 - a0 * (1.0 - a * d) * dr.exp(-power * log1p(t * (b1 + b2 * t)))
    return dr.select(some, dr.sqrt(m2) * ratio, s)


def hair_sine(x: Vector, t: Vector, spread: Optional[Float]) -> Float:
    """|X x T|, or its mean over the hairs' spread (``spread`` = d; None: none)."""
    s = dr.norm(dr.cross(x, t))
    if spread is None:
        return s
    return spread_sine(s, dr.dot(x, t), spread)


def spread_exponent(p: Float, d: Float, kappa: Float) -> Float:
    """The highlight exponent p' = p / (1 + p d (1 + kappa)) of a coat whose hairs
    spread by d (:func:`spread_variance`): as the hair turns by delta (d / 2 per axis),
    the offset beta from the cone moves by delta.(e_L + e_E), of variance d (1 + kappa)
    (kappa = e_L.e_E: the forward glint does not widen), and cos^p(beta) ~
    e^(-p beta^2 / 2) convolved with it is cos^p' with the same integral."""
    return p / (1.0 + p * d * (1.0 + kappa))


# The most the spread's highlight gains from the hairs' mean |T' x E| over |T x E|:
# where E runs within the spread of T the closed forms no longer hold
SPREAD_SINE_GAIN_MAX = 2.0


def spread_sine_gain(s: Float, c: Float, d: Float) -> Float:
    """E|T' x X| / |T x X| for X at sine s and cosine c from T, at most
    ``SPREAD_SINE_GAIN_MAX``: what a highlight that returns in proportion to |T x E|
    gains from the hairs' spread d."""
    return dr.minimum(spread_sine(s, c, d) / dr.maximum(s, EPS), SPREAD_SINE_GAIN_MAX)


def spread_highlight(geo: HairGeometry, d: Float) -> Float:
    """The spread highlight's integral over L back to its hairs' mean (docs/MODEL.md, "A
    spread of hair directions"): each hair's highlight returns in proportion to
    |T' x E|, hence E|T' x E| / |T x E| (:func:`spread_sine_gain`); and the lobe,
    widened in beta by the variance v = d (1 + kappa), sits on the cone's sin(theta_L)
    dbeta, which over beta gives sin(theta_E) e^(-v/2) of the narrow lobe's: times
    e^(v/2)."""
    return spread_sine_gain(geo.s_te, geo.c_te, d) * dr.exp(0.5 * d * (1.0 + geo.kappa))


def log_transmittance(x: Float, hair_count: Float) -> Float:
    """log(1 - alpha) = n log(1 - x/n) (n >= 1, x/n below 1); -x (n = 0)."""
    finite = hair_count >= 1.0
    n = dr.select(finite, hair_count, 1.0)
    y = dr.minimum(x / n, 1.0 - 6e-8)
    return dr.select(finite, n * log1p(-y), -x)


def opacity(x: Float, hair_count: Float) -> Float:
    """alpha = 1 - (1 - x/n)^n (n >= 1, base clamped to [0, 1]); 1 - e^-x (n = 0)."""
    return -expm1(log_transmittance(x, hair_count))


def opacity_ratio(x: Float, hair_count: Float) -> Float:
    """q(x) = alpha(x) / x, 1 at x = 0: the mean transmittance e^-(x u) of a hair at a
    depth u uniform in the coat (n = 0), and its binomial twin (n >= 1)."""
    small = x <= TINY
    return dr.select(small, 1.0, opacity(x, hair_count) / dr.select(small, 1.0, x))


def opacity_from(v: Vector, t: Vector, density: Float, area: Float,
                 hair_count: Float) -> Float:
    """alpha(V) of MODEL.md; 1 for V.z <= 0 (the grazing limit) unless x = 0."""
    return opacity(coverage(v, t, density, area), hair_count)




# -- reflectance of the reference hair (step 2b) -------------------------------



class HairGeometry:
    """The angles between T, L and E that the reflectance needs.

    c_tl = T.L, c_te = T.E, s_tl = |T x L|, s_te = |T x E|,
    kappa = cos of the angle between T x L and T x E (0 where undefined),
    sin_phi = |sin| of that angle, |L . (E x T)| / (|T x L| |T x E|), taken from the
    determinant (accurate where the angle is small, as 1 - kappa^2 is not in float32),
    cone = cos of the angle from E to the mirror cone of L.
    With a spread of the hairs' directions (``spread`` = d, :func:`spread_variance`),
    sin_phi is the root of its mean square over them: L.(E x T') = |L x E| (n.T'), n
    the normal of the plane of E and L, and E[(n.T')^2] = (n.T)^2 (1 - 3 d / 2) + d / 2,
    so that a spread coat has no plane in which view and light share all their hairs.
    """

    def __init__(self, t: Vector, l: Vector, e: Vector,
                 spread: Optional[Float] = None) -> None:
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
        det = dr.abs(dr.dot(l, dr.cross(e, t)))
        if spread is not None:
            det = dr.sqrt(det * det * (1.0 - 1.5 * spread)
                          + 0.5 * spread * dr.squared_norm(dr.cross(l, e)))
        self.sin_phi = dr.select(ok, dr.minimum(det / dr.select(ok, ss, 1.0), 1.0), 1.0)
        self.cone = dr.clip(ss - self.c_tl * self.c_te, -1.0, 1.0)


def f_dir(kappa: Float, rho_r: Float, rho_t: Float) -> Float:
    """Back (kappa = 1) versus forward (kappa = -1) scattering weight."""
    return (1.0 + kappa) * 0.5 * rho_r + (1.0 - kappa) * 0.5 * rho_t


def f_surface(l_z: Float, d: Float, w_min: Float, w_max: Float) -> Float:
    """1 + d (smoothstep(w_min, w_max, L.z) - 1): hair darkening on the shadowed side."""
    return 1.0 + d * (smoothstep(w_min, w_max, l_z) - 1.0)


def psi_diffuse(kd: Float, hair_color: Spectrum, s_tl: Float) -> Spectrum:
    """Kajiya-Kay diffuse K_d C_h |T x L| 2/pi^2 (hemispherical albedo K_d C_h)."""
    return hair_color * (kd * s_tl * TWO_OVER_PI2)


def cone_lobe(cone: Float, p: Float) -> Float:
    """max(0, cone)^p / (2 pi B(p)): the highlight's longitudinal profile, normalised.

    Zero where cone <= 0 also for p = 0, matching B(p)'s domain [-pi/2, pi/2].
    """
    pos = cone > 0.0
    c = dr.select(pos, cone, 1.0)
    lobe = dr.exp(p * dr.log(c))
    return dr.select(pos, lobe, 0.0) / (2.0 * math.pi * cos_power_integral(p))


def psi_diffuse_fibre(kd: Float, hair_color: Spectrum, s_tl: Float) -> Spectrum:
    """The same lobe as a fibre: K_d C_h |T x L| / pi^2, half the light up (albedo
    K_d C_h over the sphere): the coat's hair with multiple scattering on."""
    return hair_color * (kd * s_tl * INV_PI2)


def psi_specular(ks: Float, specular_color: Spectrum, cone: Float, p: Float) -> Spectrum:
    """K_s C_p max(0, cone)^p / (2 pi B(p))."""
    return specular_color * (ks * cone_lobe(cone, p))




# -- shadows and the blend (steps 2c-2e) ---------------------------------------



def hair_shadow(shadow: Float, alpha_l: Float) -> Float:
    """1 - s alpha(L): the light that reaches the reference hair."""
    return 1.0 - shadow * alpha_l


def depth_shadow(shadow: Float, x_e: Float, x_l: Float, hair_count: Float) -> Float:
    """The light that reaches the first hair seen along E, at its depth in the coat:
    q(x_E + 2 s x_L) / q(x_E), q = :func:`opacity_ratio` (docs/MODEL.md, "The shadow at
    depth"). The first hair lies at a depth u (a fraction of the coat's) with density
    x_E e^(-x_E u) / alpha(E), and the light reaches it through e^(-x_L u); s = 1/2 is
    that exactly, and 1 - s x_L, Goldman's, where the coat is sparse."""
    y = 2.0 * shadow * x_l
    return opacity_ratio(x_e + y, hair_count) / opacity_ratio(x_e, hair_count)


# Gauss-Legendre on [0, 1] (nodes, weights summing to 1): the first hair's depth where
# the view's and the light's paths through the coat run together (view_overlap)
_GL4 = ((0.0694318442029737, 0.1739274225687269), (0.3300094782075719, 0.3260725774312731),
        (0.6699905217924281, 0.3260725774312731), (0.9305681557970263, 0.1739274225687269))


def strip_width(density: Float, length: Float, radius_base: Float, radius_tip: Float,
                t_z: Float) -> Float:
    """c = D w^2 / T.N, w = r_b + r_t the hair's mean width: the optical depth along a
    path over which the view's and the light's strips, parting at the angle phi about
    the hair, stay together, times sin(phi) (docs/MODEL.md, "View and light through the
    same hairs"); T.N at least LAYER_TZ_MIN."""
    w = radius_base + radius_tip
    return density * w * w / dr.maximum(t_z, LAYER_TZ_MIN)


def view_overlap(x_e: Float, x_l: Float, kappa: Float, s_phi: Float,
                 c: Float) -> tuple[Float, Float]:
    """(mu, reach): where E and L lie on the same side about the hair (kappa = cos phi >
    0, phi the angle between the paths projected along T), the light's path from a
    point of the view's runs in the view's hair-free strip for an optical depth
    mu u = min(x_L, x_E / kappa) u from the first hair's depth u (to the coat's top),
    until the strips part: they share max(0, 1 - tau sin(phi) / c) of the light's strip
    at its optical depth tau, none past reach = c / sin(phi)."""
    same = kappa > EPS
    mu = dr.select(same, dr.minimum(x_l, x_e / dr.select(same, kappa, 1.0)), 0.0)
    reach = c / dr.maximum(s_phi, 1e-6)
    return mu, reach


def correlated_shadow(shadow: Float, x_e: Float, x_l: Float, kappa: Float,
                      s_phi: Float, c: Float, hair_count: Float) -> Float:
    """The shadow at depth (:func:`depth_shadow`) where the light's path runs through
    the view's hair-free strip (:func:`view_overlap`; c = 0: none): the light's
    optical depth from depth u is x_L u less the strips' overlap, ov(u) = m - m^2
    sin(phi) / (2 c), m = min(mu u, reach), so that the first hair's mean transmittance

        int_0^1 x_E e^(-x_E u) e^(-2 s (x_L u - ov(u))) du / alpha(E)

    takes, up to the depth u_1 = min(1, reach / mu) where the strips part, the exponent
    A u + beta u^2 (A = x_E + y - 2 s mu, beta = s mu^2 sin(phi) / c) by 4-point
    Gauss-Legendre in 1 - e^(-A u), and past it e^(-(x_E + y) u + s reach) exactly.
    Returned as depth_shadow times the ratio of that to the independent paths' (both
    Poisson), so that hair_count keeps its binomial form; 1x where nothing overlaps."""
    base = depth_shadow(shadow, x_e, x_l, hair_count)
    mu, reach = view_overlap(x_e, x_l, kappa, s_phi, c)
    y = 2.0 * shadow * x_l
    total = x_e + y
    u1 = dr.minimum(1.0, reach / dr.maximum(mu, TINY))
    a = dr.maximum(total - 2.0 * shadow * mu, 0.0)
    m = dr.minimum(mu, 1e15)
    beta = dr.minimum(shadow * m * m * s_phi / dr.maximum(c, TINY), 1e30)
    au = a * u1
    near = 0.0
    for node, weight in _GL4:
        v = -expm1(-au) * node                     # 1 - e^(-A u) at the node
        u = dr.select(au > 1e-3, -log1p(-v) / dr.select(au > 1e-3, a, 1.0), u1 * node)
        near = near + weight * dr.exp(-beta * u * u)
    near = near * u1 * opacity_ratio(au, 0.0)      # int_0^u1 e^(-A u - beta u^2) du
    rest = 1.0 - u1
    past = dr.select(rest > 0.0, dr.exp(dr.minimum(shadow * reach - total * u1, 0.0))
                     * rest * opacity_ratio(total * rest, 0.0), 0.0)
    gain = (near + past) / opacity_ratio(total, 0.0)
    return base * dr.maximum(gain, 1.0)


def skin_overlap(x_e: Float, x_l: Float, kappa: Float, s_phi: Float, c: Float) -> Float:
    """The optical depth by which the light's path from the skin point runs through the
    view's strip, the view having reached the skin (:func:`view_overlap` at u = 1):
    ov = m - m^2 sin(phi) / (2 c), m = min(mu, reach); the skin's shadow is then
    (1 - alpha(L)) e^ov."""
    mu, reach = view_overlap(x_e, x_l, kappa, s_phi, c)
    m = dr.minimum(mu, reach)
    return dr.clip(m - 0.5 * m * m * s_phi / dr.maximum(c, TINY), 0.0, x_l)


def lambda_skin(kd_skin: Float, skin_color: Spectrum, alpha_l: Float,
                l_z: Float) -> Spectrum:
    """(1 - alpha(L)) K_skin C_s L.z / pi: Lambertian skin under the hair's shadow."""
    return skin_color * ((1.0 - alpha_l) * kd_skin * dr.maximum(l_z, 0.0) * INV_PI)


def blend(alpha_e: Float, hair: Spectrum, skin: Spectrum) -> Spectrum:
    """alpha(E) lambda_hair + (1 - alpha(E)) lambda_skin."""
    return hair * alpha_e + skin * (1.0 - alpha_e)




# -- sampling ------------------------------------------------------------------



def horizon_arc(c_tl: Float, s_tl: Float, t_z: Float) -> Float:
    """phi_max in [0, pi]: on the cone of directions L with T.L = c_tl (|T x L| = s_tl),
    L.z = mu + rho cos(phi) with mu = c_tl T.z, rho = s_tl sqrt(1 - T.z^2) (phi about T,
    from the skin normal's side), so the cone is above the skin for |phi| < phi_max."""
    mu = c_tl * t_z
    rho = s_tl * dr.sqrt(dr.maximum(1.0 - t_z * t_z, 0.0))
    flat = rho <= EPS
    cos_max = dr.select(flat, dr.select(mu > 0.0, -1.0, 1.0),
                        dr.clip(-mu / dr.select(flat, 1.0, rho), -1.0, 1.0))
    return dr.acos(cos_max)


def sample_cone(e: Vector, t: Vector, p: Float, u_r: Float, u_a: Float,
                u_phi: Float) -> tuple[Vector, Mask]:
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


def cone_pdf(geo: HairGeometry, p: Float, t_z: Float) -> Float:
    """Solid-angle density of ``sample_cone``: cos^p(beta) / (2 phi_max B(p) |T x L|)
    above the skin, phi_max the cone's arc there (:func:`horizon_arc`)."""
    phi_max = horizon_arc(geo.c_tl, geo.s_tl, t_z)
    arc = math.pi / dr.maximum(phi_max, EPS)
    return dr.select(phi_max > 0.0, cone_lobe(geo.cone, p) * arc, 0.0) / dr.maximum(
        geo.s_tl, EPS)


def coordinate_system(n: Vector) -> tuple[Vector, Vector]:
    """Two unit vectors orthogonal to unit n and to each other (Duff et al. 2017)."""
    sign = dr.select(n.z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    vec = type(n)
    return (vec(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
            vec(b, sign + n.y * n.y * a, -n.y))


def square_to_cosine_hemisphere(u: Point2) -> Vector:
    """Cosine-weighted direction on the upper hemisphere (Malley: r = sqrt(u.x))."""
    r = dr.sqrt(u.x)
    s, c = dr.sincos(2.0 * math.pi * u.y)
    return r * c, r * s, dr.sqrt(dr.maximum(1.0 - u.x, 0.0))




# -- the coat at a point -------------------------------------------------------





class Share(Protocol):
    """What ``FurParams.hybrid`` holds (fakefur_mi.model.split.HybridShare, which the
    core does not import): the fake fur's density along a direction from the skin, and
    the full coat's."""
    @property
    def fake(self) -> Callable[[Vector], Float]: ...
    @property
    def density(self) -> Float: ...


@dataclass(eq=False, slots=True)
class LayerEnd:
    """The fur layer at one end of a chord, or where a chord meets its hair
    (fakefur_mi.model.layer.layer_chord): the coat's parameters there and, where they are
    known, the frame and the height."""
    density: Float
    hair_area: Float
    length: Float
    radius_base: Float
    radius_tip: Float
    spread: Float                 # S, the layer's top area over the skin's under it
    kappa_t: Float                # the skin's normal curvature along the hair (0: flat)
    divergence: Optional[Float] = None  # the hair field's (hair_field_spread), or None
    n: Optional[Vector] = None    # the skin's normal (world space, or the hair's frame)
    t: Optional[Vector] = None    # the hairs' roots' direction
    t_e: Optional[Vector] = None  # the hairs' direction where the chord meets them
    z: Optional[Float] = None     # the height above the skin there
    top: Optional[Float] = None   # the layer's top there


@dataclass(eq=False, slots=True)
class FurParams:
    """The coat's parameters at a skin point, as the model's functions read them.

    Goldman's (MODEL.md, Table 1) first; then the options beyond his model, each None
    (or False) where the coat has not got it, so that the functions of
    :mod:`fakefur_mi.model.coat` take Goldman's path there. A coat fills in what its
    functions need: the fur layer's ends (``layer_params``), say, only density, the
    hair's geometry, tangent and the skin's shape.
    """
    # Goldman's coat
    hair_color: Spectrum = None       # C_h
    skin_color: Spectrum = None       # C_s
    specular_color: Spectrum = None   # C_p
    kd: Float = None                  # K_d
    ks: Float = None                  # K_s
    exponent: Float = None            # p
    kd_skin: Float = None             # K_skin
    density: Float = None             # D
    hair_area: Float = None           # A_h
    hair_count: Float = None          # n_i (0: the n -> infinity limit)
    shadow: Float = None              # s
    depth_shadow: bool = False        # the hair's shadow at its depth (False: Goldman's)
    reflect: Float = None             # rho_r
    transmit: Float = None            # rho_t
    surface_attenuation: Float = None   # d
    surface_cos_min: Float = None       # w_min
    surface_cos_max: Float = None       # w_max
    tangent: Vector = None            # T, unit, in the local frame
    # the hairs' spread about T: d = 1 - E[(T'.T)^2] (spread_variance), None for none
    spread: Optional[Float] = None
    # the hair's geometry (A_h = l (r_b + r_t)): curved skin and the layer need it
    length: Optional[Float] = None
    radius_base: Optional[Float] = None
    radius_tip: Optional[Float] = None
    # multiple scattering (fakefur_mi.model.multiple)
    multiple_scattering: bool = False
    # curved skin (fakefur_mi.model.curved): (k_xx, k_xy, k_yy), the shape operator in
    # the shading frame, and the hair field's divergence delta
    curvature: Optional[tuple[Float, Float, Float]] = None
    divergence: Optional[Float] = None
    # the coat split with strands (fakefur_mi.model.split.HybridShare)
    hybrid: Optional[Share] = None
    # where a chord through the layer meets its hair: [(probability, LayerEnd)]
    # (fakefur_mi.model.layer.layer_chord), on the fur layer's outline only
    layer_hairs: Optional[list[tuple[Float, LayerEnd]]] = None
