"""The coat as the plugins see it: Goldman's core composed with the options beyond it.

Which opacity (flat or curved skin), which shadow (whole coat or split with strands),
which hair (MODEL.md's or the fibre-normalised one), whether the multiply scattered
light is added: the functions the ``fakefur`` and ``fakefur_strand`` BSDFs call.
They dispatch on the fields of :class:`~fakefur_mi.model.core.FurParams` (None where a
coat has not got an option).
"""

from __future__ import annotations

from typing import Optional

import drjit as dr

from . import curved, multiple
from . import fibre as fibre_hair
from .core import (Float, FurParams, HairGeometry, INV_PI, Mask, Point2, Spectrum, Vector,
                   cone_pdf, correlated_shadow, coverage, depth_shadow, f_dir, f_surface,
                   hair_shadow, lambda_skin, log_transmittance, opacity, psi_diffuse,
                   psi_diffuse_fibre, psi_specular, sample_cone, skin_overlap, spread_exponent,
                   spread_highlight, spread_sine, square_to_cosine_hemisphere, strip_width)
from .split import with_density


def fur_coverage(v: Vector, p: FurParams) -> Float:
    """x(V) of the coat ``p``: over flat skin (MODEL.md), or over curved skin where
    ``p`` carries the skin's curvature (:func:`fakefur_mi.model.curved.curved_coverage`)."""
    if p.curvature is None:
        return coverage(v, p.tangent, p.density, p.hair_area, p.spread)
    return curved.curved_coverage(v, p)


def fur_opacity(v: Vector, p: FurParams) -> Float:
    """alpha(V) of the coat ``p`` (:func:`fur_coverage`)."""
    return opacity(fur_coverage(v, p), p.hair_count)


# the least strand transmittance that a split coat's fake hair makes up for
STRAND_SHADOW_MIN = 0.1


def strip_scale(p: FurParams) -> Optional[Float]:
    """c of :func:`~fakefur_mi.model.core.strip_width` for the coat ``p``, or None where
    the coat gives no hair width (``hair_area`` alone: the paths taken as independent)."""
    if p.length is None:
        return None
    return strip_width(p.density, p.length, p.radius_base, p.radius_tip, p.tangent.z)


def coat_shadow(p: FurParams, x_e: Float, x_l: Float, geo: HairGeometry) -> Float:
    """The light that reaches the hair seen from E (x_e, x_l: the coat's x(E), x(L);
    geo: the HairGeometry of T, L, E, whose kappa and sin_phi place E and L about T):
    at its depth in the coat,
    the light's path through the view's hair-free strip where the coat gives the hair's
    width (p.depth_shadow, :func:`~fakefur_mi.model.core.correlated_shadow`), or
    Goldman's 1 - s alpha(L)."""
    if not p.depth_shadow:
        return hair_shadow(p.shadow, opacity(x_l, p.hair_count))
    c = strip_scale(p)
    if c is None:
        return depth_shadow(p.shadow, x_e, x_l, p.hair_count)
    return correlated_shadow(p.shadow, x_e, x_l, geo.kappa, geo.sin_phi, c, p.hair_count)


def skin_light(p: FurParams, x_e: Float, x_l: Float, geo: HairGeometry) -> Float:
    """1 - alpha(L), the light that reaches the skin, times e^ov where the light's path
    from the skin point runs through the view's strip (p.depth_shadow and the hair's
    width, :func:`~fakefur_mi.model.core.skin_overlap`)."""
    c = strip_scale(p) if p.depth_shadow else None
    if c is None:
        return 1.0 - opacity(x_l, p.hair_count)
    # in the log: at grazing angles 1 - alpha(L) underflows while e^ov overflows
    ov = skin_overlap(x_e, x_l, geo.kappa, geo.sin_phi, c)
    return dr.exp(dr.minimum(log_transmittance(x_l, p.hair_count) + ov, 0.0))


def split_shadow(e: Vector, l: Vector, p: FurParams,
                 geo: HairGeometry) -> tuple[FurParams, FurParams, Float]:
    """(p along E, p along L, the reference hair's shadow) of a coat split with
    strands (p.hybrid, a :class:`fakefur_mi.model.split.HybridShare`): the fake fur
    takes its own share of the density along each path; the strands' shadow reaches the skin point through the
    integrator's shadow ray, exp(-x_s(L)) in expectation (x_s = x(L) - x_fake(L)),
    while the hair is in the layer and sees the full coat's shadow (:func:`coat_shadow`):
    so the hair's shadow is that over exp(-x_s(L)) (at least STRAND_SHADOW_MIN)."""
    assert p.hybrid is not None, 'a coat split with strands only (p.hybrid)'
    p_e = with_density(p, p.hybrid.fake(e))
    p_l = with_density(p, p.hybrid.fake(l))
    p_full = with_density(p, p.hybrid.density)
    x_full = fur_coverage(l, p_full)
    x_fake = fur_coverage(l, p_l)
    strands = dr.maximum(dr.exp(-dr.maximum(x_full - x_fake, 0.0)), STRAND_SHADOW_MIN)
    return p_e, p_l, coat_shadow(p_full, fur_coverage(e, p_full), x_full, geo) / strands


def light_sine(geo: HairGeometry, p: FurParams) -> Float:
    """|T x L| of the diffuse lobe, or its mean over the hairs' spread (p.spread)."""
    if p.spread is None:
        return geo.s_tl
    return spread_sine(geo.s_tl, geo.c_tl, p.spread)


def highlight_exponent(geo: HairGeometry, p: FurParams) -> Float:
    """The highlight's exponent: p, or p' of the hairs' spread (:func:`spread_exponent`)."""
    if p.spread is None:
        return p.exponent
    return spread_exponent(p.exponent, p.spread, geo.kappa)


def sampling_exponent(p: FurParams) -> Float:
    """The exponent the highlight's cone is sampled with: p, or the widest p' of the
    spread (kappa = 1), so that the samples cover the lobe at every azimuth."""
    if p.spread is None:
        return p.exponent
    return spread_exponent(p.exponent, p.spread, 1.0)


def eval_lobes(e: Vector, l: Vector, p: FurParams) -> tuple[Spectrum, Spectrum]:
    """(diffuse, glossy) parts of eval(E, L) = BSDF * cos, for E.z, L.z > 0.

    diffuse = alpha(E) shadow f_dir f_surf psi_d + (1 - alpha(E)) lambda_skin
              [+ multiple_scattering(E, L), where p.multiple_scattering]
    glossy  = alpha(E) shadow f_dir f_surf psi_s

    shadow: :func:`coat_shadow`; psi_d the fibre's half where the coat has multiple
    scattering (the other half goes down into the coat, and the term brings it back).
    """
    t = p.tangent
    geo = HairGeometry(t, l, e, p.spread)
    if p.hybrid is None:
        p_e = p
        x_e = fur_coverage(e, p)
        x_l = fur_coverage(l, p)
        shadow = coat_shadow(p, x_e, x_l, geo)
    else:  # split with strands (fakefur_mi.hybrid)
        p_e, p_l, shadow = split_shadow(e, l, p, geo)
        x_e = fur_coverage(e, p_e)
        x_l = fur_coverage(l, p_l)
    alpha_e = opacity(x_e, p.hair_count)
    skin = skin_light(p, x_e, x_l, geo)
    hair = (alpha_e * shadow
            * f_dir(geo.kappa, p.reflect, p.transmit)
            * f_surface(l.z, p.surface_attenuation, p.surface_cos_min, p.surface_cos_max))
    # with the term on, the fibre's diffuse half: the other goes down into the coat, and
    # the term brings back what of it leaves
    psi_d = (psi_diffuse_fibre if p.multiple_scattering else psi_diffuse)(
        p.kd, p.hair_color, light_sine(geo, p))
    psi_s = psi_specular(p.ks, p.specular_color, geo.cone, highlight_exponent(geo, p))
    if p.spread is not None:  # the widened lobe's integral: its hairs' mean
        psi_s = psi_s * spread_highlight(geo, p.spread)
    diffuse = (psi_d * hair
               + lambda_skin(p.kd_skin, p.skin_color, 1.0 - skin, l.z) * (1.0 - alpha_e))
    glossy = psi_s * hair
    if p.multiple_scattering:
        diffuse = diffuse + multiple.multiple_scattering(e, l, p_e, alpha_e, x_e)
    return diffuse, glossy


def hair_lobes(p: FurParams, t: Vector, e: Vector, l: Vector,
               fibre: bool) -> tuple[Spectrum, Spectrum]:
    """(diffuse, glossy) of one reference hair as a fibre (no cosine: the part of a
    phase function), f_dir included: MODEL.md's psi (``fibre`` False) or the
    fibre-normalised hair (True). ``p`` holds kd, ks, exponent, reflect, transmit,
    hair_color, specular_color."""
    geo = HairGeometry(t, l, e)
    fdir = f_dir(geo.kappa, p.reflect, p.transmit)
    if fibre:
        diffuse, glossy = fibre_hair.psi_fibre(p.kd, p.hair_color, p.ks, p.specular_color,
                                    p.exponent, geo)
    else:
        diffuse = psi_diffuse(p.kd, p.hair_color, geo.s_tl)
        glossy = psi_specular(p.ks, p.specular_color, geo.cone, p.exponent)
    return diffuse * fdir, glossy * fdir


def specular_probability(e: Vector, p: FurParams) -> Float:
    """Probability of sampling the highlight cone rather than the cosine lobe.

    Proportional to the lobes' albedos (colour means): alpha(E) K_s C_p for the
    highlight, alpha(E) K_d C_h + (1 - alpha(E)) K_skin C_s for the rest; with multiple
    scattering on, each as shadowed (times g_s(E), h_1 / 2 and S of the coat's
    quadratures) and the multiple scattering's albedo M(E) added.
    """
    x_e = fur_coverage(e, p)
    alpha_e = opacity(x_e, p.hair_count)
    w_s = alpha_e * p.ks * dr.mean(p.specular_color)
    w_d = alpha_e * p.kd * dr.mean(p.hair_color)
    w_skin = (1.0 - alpha_e) * p.kd_skin * dr.mean(p.skin_color)
    if p.multiple_scattering:
        # the multiple-scattering term has the coat's quadratures at hand (the kernel
        # computes them once): the lobes' albedos as shadowed (the fibre's diffuse
        # half), and its own
        s_skin, h_1, _, _ = multiple.coat_quadrature(p, x_e)
        w_s = w_s * multiple.coat_highlight(e, p, x_e)
        w_d = (w_d * (0.5 * h_1) + w_skin * s_skin
               + dr.mean(multiple.multiple_scattering_albedo(e, p, alpha_e, x_e)))
    else:
        w_d = w_d + w_skin
    total = w_s + w_d
    return dr.select(total > 0.0, w_s / dr.select(total > 0.0, total, 1.0), 0.0)


def mixture_pdf(e: Vector, l: Vector, p: FurParams, p_spec: Float) -> Float:
    """Density of ``sample_mixture``: (1 - p_spec) L.z / pi + p_spec cone_pdf."""
    geo = HairGeometry(p.tangent, l, e)
    return ((1.0 - p_spec) * dr.maximum(l.z, 0.0) * INV_PI
            + p_spec * cone_pdf(geo, sampling_exponent(p), p.tangent.z))


def sample_mixture(e: Vector, p: FurParams, p_spec: Float, sample1: Float,
                   sample2: Point2) -> tuple[Vector, Mask, Mask]:
    """Draw L from the mixture; sample1 picks the lobe and is reused, rescaled.

    Returns (L, glossy, valid): glossy marks the highlight lobe, valid is False
    for a cone sample whose hair angle falls outside [0, pi].
    """
    glossy = sample1 < p_spec
    u = dr.select(glossy, sample1 / dr.select(glossy, p_spec, 1.0), 0.0)
    l_cone, valid_cone = sample_cone(e, p.tangent, sampling_exponent(p), u, sample2.x,
                                     sample2.y)
    l_cos = square_to_cosine_hemisphere(sample2)
    l = dr.select(glossy, l_cone, type(l_cone)(*l_cos))
    return l, glossy, dr.select(glossy, valid_cone, True)
