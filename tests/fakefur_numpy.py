"""An independent numpy (float64) implementation of MODEL.md, for the tests.

Written from MODEL.md's formulas as they stand (sines by sqrt(1 - c^2), kappa by
its closed form, B(p) by math.lgamma), not from fakefur_mi.model, so that the
two can disagree.
"""

import math

import numpy as np

DEFAULTS = dict(kd=0.5, ks=0.5, exponent=20.0, kd_skin=1.0, density=1.0, hair_area=0.15,
                hair_count=100.0, shadow=0.5, hair_shadow='depth', reflect=1.0, transmit=1.0,
                surface_attenuation=1.0, surface_cos_min=0.0, surface_cos_max=0.25,
                hair_color=(0.63759687, 0.28744084, 0.17788842),
                skin_color=(1.0, 0.4677838, 0.5332764), specular_color=(1.0, 1.0, 1.0),
                tangent=(1.0, 1.0, 3.0))


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def coverage(v, t, prm):
    """x(V): over flat skin (coverage_x), or over curved skin where prm has
    'curvature_local' (curved_coverage, as alpha takes it)."""
    if 'curvature_local' not in prm:
        return coverage_x(v, t, prm)
    kxx, kxy, kyy = prm['curvature_local']
    q = np.maximum(v[..., 0] ** 2 + v[..., 1] ** 2, 1e-300)
    kappa = np.where(q > 1e-14, (kxx * v[..., 0] ** 2 + 2 * kxy * v[..., 0] * v[..., 1]
                                 + kyy * v[..., 1] ** 2) / q, 0.5 * (kxx + kyy))
    return curved_coverage(np.atleast_2d(v), t, prm, kappa, (kxx, kxy, kyy), nodes=400,
                           divergence=prm.get('divergence'))


def alpha(v, t, prm):
    """alpha(V) of MODEL.md; over curved skin where prm has 'curvature_local', the
    shape operator (k_xx, k_xy, k_yy) in the local frame (MODEL.md, "Curved skin")."""
    if 'curvature_local' in prm:
        kxx, kxy, kyy = prm['curvature_local']
        q = np.maximum(v[..., 0] ** 2 + v[..., 1] ** 2, 1e-300)
        kappa = np.where(q > 1e-14, (kxx * v[..., 0] ** 2 + 2 * kxy * v[..., 0] * v[..., 1]
                                     + kyy * v[..., 1] ** 2) / q, 0.5 * (kxx + kyy))
        x = curved_coverage(np.atleast_2d(v), t, prm, kappa, (kxx, kxy, kyy), nodes=400,
                            divergence=prm.get('divergence'))
        return _opacity(x, prm['hair_count'])
    cos_vt = np.clip(_dot(v, t), -1.0, 1.0)
    sin_vt = mean_sine(cos_vt, spread_d(prm))
    with np.errstate(divide='ignore', invalid='ignore'):
        x = prm['density'] * prm['hair_area'] * sin_vt / v[..., 2]
    n = prm['hair_count']
    if n == 0:
        a = 1.0 - np.exp(-x)
    else:
        a = 1.0 - np.clip(1.0 - x / n, 0.0, 1.0) ** n
    return np.where(v[..., 2] > 0, a, 1.0)


def spread_d(prm):
    """d = 1 - E[(T'.T)^2] of MODEL.md's spread (von Mises-Fisher, kappa = 1 / sigma^2):
    2 sigma^2 (coth(1 / sigma^2) - sigma^2); None where the coat has none."""
    if 'spread' not in prm:
        return None
    s2 = math.radians(prm['spread']) ** 2
    if s2 == 0:
        return 0.0
    return 2 * s2 * (1 / math.tanh(1 / s2) - s2)


def mean_sine(c, d):
    """E|X x T'| over the spread d, X at cosine c from T (MODEL.md): the root of
    s^2 + d (3 c^2 - 1) / 2 times 1 - A (1 - a d) (1 + b t + c t^2)^-e, t = s^2 / (d
    (c^2)^f); sqrt(1 - c^2) for d None or 0."""
    c = np.asarray(c, dtype=np.float64)
    s2 = np.maximum(1 - c ** 2, 0.0)
    if not d:
        return np.sqrt(s2)
    m2 = np.maximum(s2 + d * (1.5 * c ** 2 - 0.5), 0.0)
    t = s2 / (d * np.maximum(c ** 2, 1e-6) ** 0.68990052)
    ratio = 1 - (1 - math.sqrt(math.pi) / 2) * (1 - 0.73549265 * d) * (
        1 + 0.26931737 * t + 0.33654377 * t * t) ** -0.45824306
    return np.sqrt(m2) * ratio


def coverage_x(v, t, prm):
    """x(V) = D A_h |V x T| / V.z over flat skin (inf where V.z <= 0); |V x T| its mean
    over the hairs' spread where prm has one."""
    cos_vt = np.clip(_dot(v, t), -1.0, 1.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(v[..., 2] > 0, prm['density'] * prm['hair_area']
                        * mean_sine(cos_vt, spread_d(prm)) / v[..., 2], np.inf)


def shadow_at_depth(x_e, x_l, prm):
    """The light that reaches the first hair seen along E (docs/MODEL.md, "The shadow at
    depth"): int_0^1 x_E e^(-x_E u) e^(-y u) du / alpha(E), y = 2 s x_L, as
    x_E / (x_E + y) alpha(x_E + y) / alpha(x_E), with the binomial alpha of hair_count n."""
    y = 2.0 * prm['shadow'] * x_l
    n = prm['hair_count']
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        total = x_e + y
        ratio = np.where(total > 0, x_e / total, 1.0)
        top = _opacity(total, n)
        bottom = _opacity(x_e, n)
        small = bottom < 1e-12          # alpha(x) ~ x (1 - x (1 - 1/n) / 2): the limit
        sparse = 1.0 - 0.5 * y * (1.0 - (1.0 / n if n else 0.0))
        return np.where(small, sparse, ratio * top / np.where(small, 1.0, bottom))


def strip_c(t, prm):
    """c = D (r_b + r_t)^2 / max(T.N, 0.05), or None without the hair's width."""
    if 'length' not in prm:
        return None
    return prm['density'] * (prm['radius_base'] + prm['radius_tip']) ** 2 / max(t[2], 0.05)


def _overlap_terms(x_e, x_l, kappa, s_phi):
    with np.errstate(divide='ignore', invalid='ignore'):
        mu = np.where(kappa > 1e-7, np.minimum(x_l, x_e / np.where(kappa > 1e-7, kappa, 1)), 0)
    return mu, s_phi


def correlation_gain(x_e, x_l, kappa, s_phi, c, prm, nodes=2000):
    """The Poisson shadow at depth with the light's path through the view's hair-free
    strip over the same without it (MODEL.md, "View and light through the same hairs"),
    by a midpoint rule of ``nodes`` points in v = 1 - e^(-x_E u) over the first hair's
    depth; per row."""
    mu, s_phi = _overlap_terms(x_e, x_l, kappa, s_phi)
    s = prm['shadow']
    out = np.ones(len(x_e))
    for i in range(len(x_e)):
        xe, xl = float(x_e[i]), float(x_l[i])
        if not (np.isfinite(xe) and np.isfinite(xl)):
            continue
        if xe < 1e-9:
            u = (np.arange(nodes) + 0.5) / nodes
        else:
            v = (np.arange(nodes) + 0.5) / nodes * -np.expm1(-xe)
            u = -np.log1p(-v) / xe
        reach = c / max(s_phi[i], 1e-6)
        m = np.minimum(mu[i] * u, reach)
        ov = m - m * m * s_phi[i] / (2 * c)
        w = np.exp(-2 * s * xl * (u - u[0]))   # the light's way, scaled: no underflow
        out[i] = np.sum(w * np.exp(2 * s * ov)) / np.sum(w)
    return np.maximum(out, 1.0)


def skin_gain(x_e, x_l, kappa, s_phi, c):
    """e^ov: the skin's light where the light's path runs through the view's strip."""
    mu, s_phi = _overlap_terms(x_e, x_l, kappa, s_phi)
    with np.errstate(divide='ignore', invalid='ignore'):
        reach = c / np.maximum(s_phi, 1e-6)
    m = np.minimum(mu, reach)
    return np.exp(np.clip(m - m * m * s_phi / (2 * c), 0, x_l))


def normal_curvature(v, k):
    """kappa along the tangential part of rows v (N, 3), k = (k_xx, k_xy, k_yy)."""
    kxx, kxy, kyy = k
    v = np.atleast_2d(v)
    q = v[:, 0] ** 2 + v[:, 1] ** 2
    with np.errstate(divide='ignore', invalid='ignore'):
        kn = (kxx * v[:, 0] ** 2 + 2 * kxy * v[:, 0] * v[:, 1] + kyy * v[:, 1] ** 2) / q
    return np.where(q > 1e-14, kn, 0.5 * (kxx + kyy))


def curved_coverage(v, t, prm, kappa, k, nodes=4000, divergence=None):
    """x(V) over curved skin (MODEL.md, "Curved skin") for rows of unit vectors v (N, 3),
    ``kappa`` (N,) the normal curvature along each, ``k`` = (k_xx, k_xy, k_yy): built in
    2D over each section's circle, the hair a straight line from the skin (its height
    and slope tabulated along it, the table inverted by interpolation), the path a
    straight line from the skin point (its height and the normal's turn under it from
    the circle), the midpoint rule with ``nodes`` points. ``divergence``: the hair
    field's divergence delta, the hairs a distance t along them counted max(1 - delta t,
    0) times (MODEL.md, "The hair field's divergence")."""
    t = np.asarray(t, np.float64) / np.linalg.norm(t)
    length = prm['length']
    tz = max(t[2], 0.05)
    kt = max(float(normal_curvature(t, k)[0]), 0.0)
    # the hair: distance tau along it -> height above the skin and sin of its elevation
    tau = np.linspace(0.0, length, 20001)
    if kt > 0:
        r = 1.0 / kt
        rad = np.hypot(tau * math.sqrt(1 - tz * tz), r + tau * tz)
        z_h = rad - r
        sin_e = (r * tz + tau) / rad
        sin_d = (r * t[2] + tau) / rad
    else:
        z_h, sin_e, sin_d = tau * tz, np.full_like(tau, tz), np.full_like(tau, t[2])
    top = z_h[-1]
    mean = 0.5 * (k[0] + k[2])
    gauss = k[0] * k[2] - k[1] ** 2
    tt = np.hypot(t[0], t[1])
    t_az = np.array([t[0], t[1]]) / tt if tt > 1e-12 else np.array([0.0, 0.0])
    out = np.empty(len(v))
    for i, (vv, kv) in enumerate(zip(np.asarray(v, np.float64), np.maximum(kappa, 0))):
        vt = np.array([vv[0], vv[1], 0.0])
        q = np.linalg.norm(vt)
        u = vt / q if q > 1e-12 else np.array([1.0, 0.0, 0.0])
        w = np.cross([0.0, 0.0, 1.0], u)
        if kv > 0:  # leaves the layer where |x - centre| = 1/kv + top
            r = 1.0 / kv
            b = r * vv[2]
            s_exit = -b + math.sqrt(b * b + 2 * r * top + top * top)
        else:
            s_exit = top / vv[2]
        s = (np.arange(nodes) + 0.5) / nodes * s_exit
        if kv > 0:
            d = np.stack([s * q, r + s * vv[2]], 1)  # in the section: (along u, along N)
            rad = np.linalg.norm(d, axis=1)
            z = rad - r
            sb, cb = d[:, 0] / rad, d[:, 1] / rad
        else:
            z, sb, cb = s * vv[2], np.zeros(nodes), np.ones(nodes)
        # V in the frame under the path: (u, w, N) turned by the normal's turn about w
        v_loc = np.stack([cb * (vv @ u) - sb * vv[2], np.full(nodes, vv @ w),
                          sb * (vv @ u) + cb * vv[2]], 1)
        at = np.interp(z, z_h, tau)
        se, sd = np.interp(z, z_h, sin_e), np.interp(z, z_h, sin_d)
        cd = np.sqrt(np.maximum(1 - sd * sd, 0))
        t_here = (np.outer(cd, t_az[0] * np.array([1.0, 0, 0]) + t_az[1] * np.array([0, 1.0, 0]))
                  + np.outer(sd, [0.0, 0.0, 1.0])) if tt > 1e-12 else np.tile([0.0, 0, 1], (nodes, 1))
        # t_here is in the local frame (x, y, N); v_loc in (u, w, N): bring it to (x, y, N)
        v_xyz = np.outer(v_loc[:, 0], u) + np.outer(v_loc[:, 1], w) + np.outer(v_loc[:, 2], [0, 0, 1.0])
        sin_vt = mean_sine(np.sum(v_xyz * t_here, axis=1), spread_d(prm))
        rb, rt = prm['radius_base'], prm['radius_tip']
        taper = (rb + (rt - rb) * np.clip(at / length, 0, 1)) / (0.5 * (rb + rt))
        thin = 1.0 / (1.0 + 2 * mean * z + gauss * z * z)
        if divergence is not None:
            thin = thin * np.maximum(1.0 - divergence * at, 0.0)
        sigma = prm['density'] * prm['hair_area'] / length * sin_vt / se * taper * thin
        out[i] = sigma.sum() * s_exit / nodes
    return out


def beta_integral(p):
    return math.sqrt(math.pi) * math.exp(math.lgamma((p + 1) / 2) - math.lgamma(p / 2 + 1))


def smoothstep(a, b, x):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def reference_hair(e, l, t, prm, spread=True):
    """(f_dir, psi_d, psi_s) of the reference hair with unit tangent t (MODEL.md 2b);
    averaged over the hairs' spread where prm has one (``spread``: the coat's hair,
    not one strand's)."""
    c_tl, c_te = _dot(t, l), _dot(t, e)
    s_tl = np.sqrt(np.maximum(1 - c_tl ** 2, 0))
    s_te = np.sqrt(np.maximum(1 - c_te ** 2, 0))
    with np.errstate(divide='ignore', invalid='ignore'):
        kappa = (_dot(l, e) - c_tl * c_te) / (s_tl * s_te)
    kappa = np.where(s_tl * s_te > 1e-12, kappa, 0.0)
    fdir = (1 + kappa) / 2 * prm['reflect'] + (1 - kappa) / 2 * prm['transmit']
    ch, cp, p = np.asarray(prm['hair_color']), np.asarray(prm['specular_color']), prm['exponent']
    d = spread_d(prm) if spread else None
    cone = -c_tl * c_te + s_tl * s_te
    if d is not None:   # the hairs' spread: the mean |T' x L|, the widened highlight
        s_tl = mean_sine(c_tl, d)
        p = p / (1 + p * d * (1 + kappa))
    psi_d = prm['kd'] * ch[None, :] * (s_tl * 2 / math.pi ** 2)[:, None]
    lobe = np.where(cone > 0, np.maximum(cone, 0) ** p, 0.0)  # 0^0 = 0 outside the lobe
    b_p = np.vectorize(beta_integral)(p) if np.ndim(p) else beta_integral(p)
    psi_s = prm['ks'] * cp[None, :] * (lobe / (2 * math.pi * b_p))[:, None]
    if d is not None:   # the widened lobe's integral back to its hairs' mean
        with np.errstate(divide='ignore', invalid='ignore'):
            gain = np.minimum(mean_sine(c_te, d) / np.maximum(s_te, 1e-7), 2.0)
        psi_s = psi_s * (gain * np.exp(0.5 * d * (1 + kappa)))[:, None]
    return fdir, psi_d, psi_s


def eval_fakefur(e, l, prm, components=(True, True)):
    """eval(E, L) (BSDF times cosine) for arrays of unit vectors e, l of shape (N, 3),
    with the multiple-scattering term unless prm['multiple_scattering'] is False.

    Returns an (N, 3) array: one column per colour channel.
    """
    t = np.asarray(prm['tangent'], dtype=np.float64)
    t = t / np.linalg.norm(t)
    fdir, psi_d, psi_s = reference_hair(e, l, t, prm)
    fsurf = 1 + prm['surface_attenuation'] * (
        smoothstep(prm['surface_cos_min'], prm['surface_cos_max'], l[:, 2]) - 1)
    cs = np.asarray(prm['skin_color'])
    psi_hair_d = (fdir * fsurf)[:, None] * psi_d
    psi_hair_s = (fdir * fsurf)[:, None] * psi_s
    a_e, a_l = alpha(e, t, prm), alpha(l, t, prm)
    depth = prm.get('hair_shadow', 'depth') == 'depth'
    if depth:
        x_e, x_l = coverage(e, t, prm), coverage(l, t, prm)
        shadow = shadow_at_depth(x_e, x_l, prm)
        c = strip_c(t, prm)
        if c is not None:   # the light's path through the view's strip
            c_tl, c_te = _dot(t, l), _dot(t, e)
            with np.errstate(divide='ignore', invalid='ignore'):
                ss = np.sqrt((1 - c_tl ** 2) * (1 - c_te ** 2))
                kap = (_dot(l, e) - c_tl * c_te) / ss
                det = np.abs(_dot(l, np.cross(e, t[None, :])))
                d = spread_d(prm)
                if d is not None:   # the spread: the mean square over the hairs
                    lxe = np.linalg.norm(np.cross(l, e), axis=1)
                    det = np.sqrt(det ** 2 * (1 - 1.5 * d) + 0.5 * d * lxe ** 2)
                sphi = det / ss
            ok = np.isfinite(kap) & (ss > 1e-12)
            kap = np.where(ok, np.clip(kap, -1, 1), 0.0)
            sphi = np.where(ok, np.clip(sphi, 0, 1), 1.0)
            shadow = shadow * correlation_gain(x_e, x_l, kap, sphi, c, prm)
            a_l = 1 - (1 - a_l) * skin_gain(x_e, x_l, kap, sphi, c)
        shadow = shadow[:, None]
    else:
        shadow = (1 - prm['shadow'] * a_l)[:, None]
    if prm.get('multiple_scattering', True):  # the fibre's half of the diffuse goes up
        psi_hair_d = 0.5 * psi_hair_d
    skin = ((1 - a_l) * prm['kd_skin'] * l[:, 2] / math.pi)[:, None] * cs[None, :]
    out = np.zeros((len(e), 3))
    if components[0]:
        out += a_e[:, None] * shadow * psi_hair_d + (1 - a_e)[:, None] * skin
        if prm.get('multiple_scattering', True):
            out += multiple_scattering(e, l, t, prm)
    if components[1]:
        out += a_e[:, None] * shadow * psi_hair_s
    front = (e[:, 2] > 0) & (l[:, 2] > 0)
    return np.where(front[:, None], out, 0.0)


def eval_strand(e, l, t, prm):
    """fakefur_strand's eval: f_dir (psi_d + psi_s) of the reference hair with the
    strand's own tangent t, on the whole sphere (no f_surface, no shadows)."""
    t = np.asarray(t, dtype=np.float64)
    fdir, psi_d, psi_s = reference_hair(e, l, t / np.linalg.norm(t), prm, spread=False)
    return fdir[:, None] * (psi_d + psi_s)


def longitudinal_lobe(c_te, s_te, c_tl, s_tl, v):
    """d'Eon et al. 2011's M_v (sin theta = T.V, cos theta = |T x V|), float64, through
    scipy's exponentially scaled I0: exp(a - b - 1/v) i0e(a) / (v (1 - exp(-2/v)))."""
    from scipy.special import i0e
    a, b = s_te * s_tl / v, c_te * c_tl / v
    return i0e(a) * np.exp(a - b - 1 / v) / (v * -np.expm1(-2 / v))


def eval_strand_fibre(e, l, t, prm):
    """fakefur_strand's eval with normalization "fibre": f_dir (K_d C_h |T x L| / pi^2
    + K_s C_p M_v / (2 pi)), v = 1/p (docs/MODEL.md)."""
    t = np.asarray(t, dtype=np.float64)
    t = t / np.linalg.norm(t)
    fdir, _, _ = reference_hair(e, l, t, prm)
    c_tl, c_te = _dot(t, l), _dot(t, e)
    s_tl = np.sqrt(np.maximum(1 - c_tl ** 2, 0))
    s_te = np.sqrt(np.maximum(1 - c_te ** 2, 0))
    v = 1 / np.clip(prm['exponent'], 1e-4, 1e4)
    ch, cp = np.asarray(prm['hair_color']), np.asarray(prm['specular_color'])
    diffuse = prm['kd'] * ch[None, :] * (s_tl / math.pi ** 2)[:, None]
    specular = prm['ks'] * cp[None, :] * (longitudinal_lobe(c_te, s_te, c_tl, s_tl, v)
                                          / (2 * math.pi))[:, None]
    return fdir[:, None] * (diffuse + specular)


def comb_tangent(comb, n, lift_degrees):
    """The combed hair direction (world frame): comb projected into the plane of the
    unit normal n, normalised, lifted out of it by lift_degrees; n where the
    projection vanishes."""
    comb, n = np.asarray(comb, np.float64), np.asarray(n, np.float64)
    t = comb - _dot(comb, n)[..., None] * n
    norm = np.linalg.norm(t, axis=-1, keepdims=True)
    a = math.radians(lift_degrees)
    with np.errstate(divide='ignore', invalid='ignore'):
        h = math.cos(a) * t / norm + math.sin(a) * n
    return np.where(norm > 1e-6, h, n)


# -- multiple scattering (docs/MODEL.md, "Multiple scattering") ---------------------

_gz, _gw = np.polynomial.legendre.leggauss(6)
_z = np.repeat(0.5 + 0.5 * _gz, 3)
_phi = 2 * np.pi * ((np.arange(3)[None, :] + 0.5 + 0.5 * (np.arange(6)[:, None] % 2)) / 3).ravel()
MS_QUADRATURE = np.stack([np.sqrt(1 - _z ** 2) * np.cos(_phi),
                          np.sqrt(1 - _z ** 2) * np.sin(_phi), _z], axis=1)
MS_WEIGHTS = np.repeat(0.5 * _gw / 3, 3)      # sum 1: int g dOmega = 2 pi sum w g
MS_BETA = list(zip(*np.polynomial.legendre.leggauss(6)))  # over the lobe's visible offsets


def quadrature_about(t):
    """MS_QUADRATURE turned about the normal by the azimuth of the hair t (MODEL.md: the
    rule sits against the hair, not the frame); unturned for a hair along the normal."""
    if math.hypot(t[0], t[1]) <= 1e-7:
        return MS_QUADRATURE
    a = math.atan2(t[1], t[0])
    turn = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0],
                     [0, 0, 1]])
    return MS_QUADRATURE @ turn.T


def _opacity(x, n):
    return 1.0 - np.exp(-x) if n == 0 else 1.0 - np.clip(1.0 - x / n, 0.0, 1.0) ** n


def _fsurf(z, prm):
    return 1 + prm['surface_attenuation'] * (
        smoothstep(prm['surface_cos_min'], prm['surface_cos_max'], z) - 1)


def _circle_rise(c, kappa, d):
    """The distance along a line from the skin, at cos c to the normal, to the height d
    over a circle of curvature kappa (>= 0): the root of s^2 + 2 R c s = 2 R d + d^2."""
    c = np.asarray(c, np.float64)
    if kappa <= 0:
        return d / c
    r = 1.0 / kappa
    return -r * c + np.sqrt((r * c) ** 2 + 2 * r * d + d * d)


def _circle_height(c, kappa, s):
    """The height over that circle after a distance s along the line."""
    if kappa <= 0:
        return s * c
    r = 1.0 / kappa
    return math.sqrt(r * r + s * s + 2 * r * s * c) - r


def rule_path_ratio(q, t, prm):
    """Over curved skin, the quadrature's scale of x(q): the path's length to the top of
    the layer over the circle of q's normal curvature, over the flat path's (MODEL.md,
    "The integrals in the kernel")."""
    k = prm['curvature_local']
    tz = max(t[2], 0.05)
    top = _circle_height(tz, max(float(normal_curvature(t, k)[0]), 0.0), prm['length'])
    kq = np.maximum(normal_curvature(q, k), 0.0)
    return np.array([_circle_rise(qz, kk, top) for qz, kk in zip(q[:, 2], kq)]) * q[:, 2] / top


def white_albedo_parts(v, t, prm):
    """(S, h_1(v), h_u, d_1(v), g_s(v)) of the white coat by MODEL.md's quadratures, for
    rows of unit vectors v (N, 3): S and h_u are scalars, the rest (N,). h_1, h_u and
    d_1 with unit weight, as ratios to the rule's int |T x L|; g_s the highlight's."""
    x0, n, s = prm['density'] * prm['hair_area'], prm['hair_count'], prm['shadow']
    depth = prm.get('hair_shadow', 'depth') == 'depth'
    q = quadrature_about(t)
    d = spread_d(prm)
    s_tq = mean_sine(q @ t, d)
    x_q = x0 * s_tq / q[:, 2]
    if 'curvature_local' in prm:
        x_q = x_q * rule_path_ratio(q, t, prm)
    a_q = _opacity(x_q, n)
    wq = MS_WEIGHTS
    w_f = wq * _fsurf(q[:, 2], prm) * s_tq   # f_surf: the light that reaches a hair
    w_t = wq * s_tq                          # and not the light that leaves it
    norm = np.sum(wq * s_tq)
    x_v = coverage(v, t, prm)
    if depth:
        # the first hair's shadow, per (view, direction of the rule)
        sh1 = shadow_at_depth(x_v[:, None], x_q[None, :], prm)
        y = 2 * s * x_q
        h_u = np.sum(w_t * np.where(y > 0, _opacity(y, n) / np.where(y > 0, y, 1), 1.0)) / norm
        # its down half: int_0^1 x_E e^(-x_E u) e^(-y (1 - u)) du / (1 - e^(-x_E)), Poisson
        xe = x_v[:, None]
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            diff = xe - y[None, :]
            close = np.abs(diff) < 1e-6
            down = np.where(close, xe * np.exp(-y[None, :]),
                            xe * (np.exp(-y[None, :]) - np.exp(-xe)) / np.where(close, 1, diff))
            down = down / -np.expm1(-xe)
        down = np.where(np.isfinite(down), down, 0.0)
        d_1 = np.sum(w_t[None, :] * np.minimum(down, 1.0), axis=1) / norm
    else:
        sh1 = np.broadcast_to(1 - s * a_q, (len(v), len(q)))
        h_u = np.sum(w_t * (1 - s * a_q)) / norm
        d_1 = np.full(len(v), h_u)
    h_1 = np.sum(w_f[None, :] * sh1, axis=1) / norm
    mean_alpha = 2 * np.sum(wq * a_q * q[:, 2])
    c_tv = v @ t
    s_tv = np.linalg.norm(np.cross(t[None, :], v), axis=1)
    th_v, th_t = np.arccos(np.clip(c_tv, -1, 1)), math.acos(min(max(t[2], -1.0), 1.0))
    p_s = prm['exponent'] if not d else prm['exponent'] / (1 + prm['exponent'] * d)
    reach = 3.5 / math.sqrt(p_s + 2)
    lo = np.max([np.full(len(v), -min(math.pi / 2, reach)), math.pi / 2 - th_v - th_t, -th_v],
                axis=0)
    hi = np.min([np.full(len(v), min(math.pi / 2, reach)), 1.5 * math.pi - th_v - th_t,
                 math.pi - th_v], axis=0)
    span = np.maximum(hi - lo, 0.0)
    g_s = np.zeros(len(v))
    for node, wb in MS_BETA:
        beta = lo + span * (0.5 + 0.5 * node)
        s_b, c_b = np.sin(beta), np.cos(beta)
        lobe = 0.5 * wb * span * np.maximum(c_b, 0.0) ** p_s / beta_integral(p_s)
        c_l = s_tv * s_b - c_tv * c_b          # theta_L = pi - theta_V - beta
        s_l = np.maximum(s_tv * c_b + c_tv * s_b, 0.0)
        mu, rho = c_l * t[2], s_l * math.sqrt(max(1 - t[2] ** 2, 0.0))
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.clip(-mu / rho, -1, 1)
            split = np.clip((prm['surface_cos_max'] - mu) / rho, -1, 1)
        phi_max = np.where(rho > 1e-7, np.arccos(ratio), np.where(mu > 0, math.pi, 0.0))
        # f_surf is 1 on the arc where L.z >= w_max, and turns down on the rest
        phi_c = np.minimum(np.where(rho > 1e-7, np.arccos(split),
                                    np.where(mu >= prm['surface_cos_max'], phi_max, 0.0)),
                           phi_max)
        arc = np.zeros(len(v))
        # the arc where f_surf is 1 by its midpoint, the arc where it falls by 2 points
        for a0, a1, k in ((0.0, phi_c, 1), (phi_c, phi_max, 2)):
            for node_p, wp in zip(*np.polynomial.legendre.leggauss(k)):
                z = np.maximum(mu + rho * np.cos(a0 + (a1 - a0) * (0.5 + 0.5 * node_p)), 1e-7)
                x_l = x0 * (mean_sine(c_l, d) if d else s_l) / z
                sh = (shadow_at_depth(x_v, x_l, prm) if depth
                      else 1 - s * _opacity(x_l, n))
                arc += 0.5 * wp * (a1 - a0) * sh * _fsurf(z, prm)
        g_s += lobe * s_l / math.pi * arc
    if d:   # the spread's gain on the highlight, at its azimuth-mean width
        with np.errstate(divide='ignore', invalid='ignore'):
            g_s = g_s * np.minimum(mean_sine(c_tv, d) / np.maximum(s_tv, 1e-7), 2.0) * math.exp(d / 2)
    return 1 - mean_alpha, h_1, h_u, d_1, g_s


def multiple_scattering(e, l, t, prm):
    """M(E) L.z / pi, per row of e, l (MODEL.md, "Its colour"): the chain of bounces
    between hair and skin, A(E), less the coat's single-scattering albedo E_1(E) (the
    fibre's diffuse half), clipped at 0, both written as MODEL.md states them."""
    ch, cs = np.asarray(prm['hair_color']), np.asarray(prm['skin_color'])
    cp = np.asarray(prm['specular_color'])
    k = prm['kd'] + prm['ks']
    kd_w, ks_w = (prm['kd'] / k, prm['ks'] / k) if k > 0 else (0.5, 0.5)
    s_skin, h_1, h_u, d_1, g_s = white_albedo_parts(e, t, prm)
    a_e = alpha(e, t, prm)[:, None]
    rho = 0.5 * (prm['reflect'] + prm['transmit'])
    a_h = np.clip((prm['kd'] * ch + prm['ks'] * cp) * rho, 0, 1)[None]
    a_s = np.clip(prm['kd_skin'] * cs, 0, 1)[None]
    # the later hairs: R_H = a_h (h/2 + h/2 R_K + (1 - h) R_H), R_K = a_s (S + (1 - S) R_H)
    h = h_u
    with np.errstate(divide='ignore', invalid='ignore'):
        r_h = np.where((a_h >= 1) & (a_s >= 1), 1.0, a_h * 0.5 * h * (1 + a_s * s_skin) / (
            1 - a_h * (1 - h + 0.5 * h * a_s * (1 - s_skin))))
    r_k = a_s * (s_skin + (1 - s_skin) * r_h)
    # the first hair seen from E: its single scattering, then what it keeps back, of
    # which sigma_1 reaches the skin
    first = rho * (prm['kd'] * ch[None] * 0.5 * h_1[:, None] + prm['ks'] * cp[None] * g_s[:, None])
    escape = kd_w * 0.5 * h_1 + ks_w * g_s
    sigma_1 = np.clip(0.5 * d_1 / np.maximum(1 - escape, 1e-7), 0, 1)[:, None]
    kept = np.maximum(np.clip((prm['kd'] * ch + prm['ks'] * cp) * rho, None, 1)[None] - first, 0)
    chain = a_e * (first + kept * (sigma_1 * r_k + (1 - sigma_1) * r_h)) + (1 - a_e) * r_k
    single = a_e * first + (1 - a_e) * a_s * s_skin
    return np.maximum(chain - single, 0) * (np.maximum(l[:, 2], 0.0) / math.pi)[:, None]
