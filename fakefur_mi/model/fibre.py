"""The fibre-normalised reference hair: Goldman's hair as a fibre that conserves energy.

d'Eon et al. (2011)'s longitudinal lobe in place of the cone's ``cos^p`` profile, so
that the hair scatters K_d C_h + K_s C_p of the light into the whole sphere: the hair
of the strand references and of the fur layer's outline (docs/MODEL.md).
"""

from __future__ import annotations

import math

import drjit as dr

from .core import (Float, HairGeometry, INV_PI, Mask, Point2, Spectrum, Vector,
                   coordinate_system, log1p)


# I0's series holds to float32 precision below this argument; above it the
# asymptotic expansion of log I0 does.
I0_SERIES_MAX = 12.0


I0_TERMS = 16


LOG_2PI = math.log(2.0 * math.pi)


def bessel_i0(x: Float) -> Float:
    """I_0(x), the modified Bessel function, by its series (x <= I0_SERIES_MAX)."""
    q = 0.25 * x * x
    term = x * 0.0 + 1.0
    total = term
    for k in range(1, I0_TERMS):
        term = term * q / float(k * k)
        total = total + term
    return total


def log_bessel_i0_scaled(x: Float) -> Float:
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


def fibre_variance(p: Float) -> Float:
    """v = 1/p: the longitudinal variance of a cos^p lobe (cos^p x ~ exp(-p x^2 / 2)),
    kept in [1e-4, 1e4] (p = 0: a uniform lobe)."""
    return 1.0 / dr.clip(p, 1e-4, 1e4)


def longitudinal_lobe(c_te: Float, s_te: Float, c_tl: Float, s_tl: Float,
                      v: Float) -> Float:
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


def psi_fibre(kd: Float, hair_color: Spectrum, ks: Float, specular_color: Spectrum,
              p: Float, geo: HairGeometry) -> tuple[Spectrum, Spectrum]:
    """The reference hair as a fibre that scatters into the whole sphere (no cosine):
    its integral over all L is K_d C_h + K_s C_p for every E (times f_dir <= 1)."""
    diffuse = kd * hair_color * geo.s_tl * (INV_PI * INV_PI)
    m = longitudinal_lobe(geo.c_te, geo.s_te, geo.c_tl, geo.s_tl, fibre_variance(p))
    specular = ks * specular_color * m * (0.5 * INV_PI)
    return diffuse, specular


def sample_longitudinal(c_te: Float, s_te: Float, v: Float, u1: Float,
                        u2: Float) -> tuple[Float, Float]:
    """(sin theta_L, cos theta_L) drawn exactly from M_v(theta_E, .) cos theta_L: a
    von Mises-Fisher direction of concentration 1/v about the mirror direction, of
    which M is the longitude's density (d'Eon et al. 2011; pbrt-v4's sampling)."""
    x = dr.maximum(u1 + (1.0 - u1) * dr.exp(-2.0 / v), 1e-7)
    cos_t = dr.maximum(1.0 + v * dr.log(x), -1.0)
    sin_t = dr.sqrt(dr.maximum(1.0 - cos_t * cos_t, 0.0))
    sin_l = dr.clip(-cos_t * c_te + sin_t * dr.cos(2.0 * math.pi * u2) * s_te, -1.0, 1.0)
    return sin_l, dr.sqrt(dr.maximum(1.0 - sin_l * sin_l, 0.0))


def fibre_specular_probability(kd: Float, hair_color: Spectrum, ks: Float,
                               specular_color: Spectrum) -> Float:
    """Probability of sampling the fibre's highlight lobe rather than the uniform sphere:
    the lobes' albedos, K_s C_p and K_d C_h (colour means)."""
    w_s = ks * dr.mean(specular_color)
    total = w_s + kd * dr.mean(hair_color)
    return dr.select(total > 0.0, w_s / dr.select(total > 0.0, total, 1.0), 0.5)


def fibre_pdf(geo: HairGeometry, p: Float, p_spec: Float) -> Float:
    """Density of ``sample_fibre``: (1 - p_spec) / (4 pi) + p_spec M_v / (2 pi)."""
    m = longitudinal_lobe(geo.c_te, geo.s_te, geo.c_tl, geo.s_tl, fibre_variance(p))
    return (1.0 - p_spec) * (0.25 * INV_PI) + p_spec * m * (0.5 * INV_PI)


def sample_fibre(e: Vector, t: Vector, p: Float, p_spec: Float, sample1: Float,
                 sample2: Point2) -> tuple[Vector, Mask]:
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
