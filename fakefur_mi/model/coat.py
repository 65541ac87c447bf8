"""The coat as the plugins see it: Goldman's core composed with the options beyond it.

Which opacity (flat or curved skin), which shadow (whole coat or split with strands),
which hair (MODEL.md's or the fibre-normalised one), whether the multiply scattered
light is added: the functions the ``fakefur`` and ``fakefur_strand`` BSDFs call.
They dispatch on the fields of :class:`~fakefur_mi.model.core.FurParams` (None where a
coat has not got an option).
"""

import drjit as dr

from . import curved, multiple
from . import fibre as fibre_hair
from .core import (INV_PI, HairGeometry, cone_pdf, coverage, f_dir, f_surface,
                   hair_shadow, lambda_skin, opacity, psi_diffuse, psi_specular,
                   sample_cone, square_to_cosine_hemisphere)
from .split import with_density


def fur_coverage(v, p):
    """x(V) of the coat ``p``: over flat skin (MODEL.md), or over curved skin where
    ``p`` carries the skin's curvature (:func:`fakefur_mi.model.curved.curved_coverage`)."""
    if p.curvature is None:
        return coverage(v, p.tangent, p.density, p.hair_area)
    return curved.curved_coverage(v, p)


def fur_opacity(v, p):
    """alpha(V) of the coat ``p`` (:func:`fur_coverage`)."""
    return opacity(fur_coverage(v, p), p.hair_count)


# the least strand transmittance that a split coat's fake hair makes up for
STRAND_SHADOW_MIN = 0.1


def split_shadow(e, l, p):
    """(p along E, p along L, the reference hair's shadow) of a coat split with
    strands (p.lod, a :class:`fakefur_mi.model.split.Share`): the fake fur takes its own share of the density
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


def eval_lobes(e, l, p):
    """(diffuse, glossy) parts of eval(E, L) = BSDF * cos, for E.z, L.z > 0.

    diffuse = alpha(E) (1 - s alpha(L)) f_dir f_surf psi_d + (1 - alpha(E)) lambda_skin
              [+ multiple_scattering(E, L), where p.multiple_scattering]
    glossy  = alpha(E) (1 - s alpha(L)) f_dir f_surf psi_s
    """
    t = p.tangent
    if p.lod is None:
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
    if p.multiple_scattering:
        diffuse = diffuse + multiple.multiple_scattering(e, l, p_e, alpha_e)
    return diffuse, glossy


def hair_lobes(p, t, e, l, fibre):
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
    if p.multiple_scattering:
        # the multiple-scattering term has the coat's quadratures at hand (the kernel
        # computes them once): the lobes' albedos as shadowed, and its own
        s_skin, h_d, _ = multiple.coat_quadrature(p, 1.0)
        w_s = w_s * multiple.coat_highlight(e, p, 1.0)
        w_d = (w_d * h_d + w_skin * s_skin
               + dr.mean(multiple.multiple_scattering_albedo(e, p, alpha_e)))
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
