"""What the fit measures of its loss near a point: directions, Jacobians, curvature.

The polish and the report look at the loss along the latents' components
(:func:`directions`: one per scalar, per colour channel, or one for all of a bitmap's
values): forward-mode Jacobians of the render (:func:`jacobians`), the Gauss-Newton
curvature from two independent ones (:func:`gauss_newton`), decorrelated gradient
samples (:func:`gradient_samples`), and the loss gap between two points rendered with
common random numbers (:func:`paired_loss_gap`).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .problem import Direction, Jacobians, Latent, Latents, Problem, REL_EPS


def to_dr(lat: Latent, x: ArrayLike) -> Any:
    """A latent's value (numpy) as its Dr.Jit type."""
    return type(lat.init)(np.asarray(x, np.float32))


def as_dirs(values: Latents, dirs: Sequence[Direction], latents: Sequence[Latent]) -> np.ndarray:
    """A {key: latent array} as its components along ``dirs``."""
    return np.array([along(values[latents[i].key], c) for _, i, c in dirs])


def gradient_samples(prob: Problem, at: Latents, dirs: Sequence[Direction], spp: int,
                     seed: int, n: int) -> np.ndarray:
    """``n`` decorrelated gradients of the loss at latents ``at`` along ``dirs``."""
    latents = prob.latents
    values = {lat.key: to_dr(lat, at[lat.key]) for lat in latents}
    out = []
    for r in range(n):
        _, g = prob.gradient(values, spp, seed + 1009 * (r + 1))
        out.append([along(g[latents[i].key], c) for _, i, c in dirs])
    return np.array(out)


def primal_loss(prob: Problem, at: Latents, spp: int, seed: int) -> float:
    """The loss at latents ``at`` (key -> numpy) from one render per view, no AD."""
    prob.apply({lat.key: to_dr(lat, at[lat.key]) for lat in prob.latents})
    return prob.primal_loss(spp, seed)


def paired_loss_gap(prob: Problem, a: Latents, b: Latents, spp: int,
                    seed: int) -> tuple[float, float]:
    """(mean, standard error) of loss(b) - loss(a), rendered with common random numbers."""
    gaps = np.array([primal_loss(prob, b, spp, seed + 17 * r)
                     - primal_loss(prob, a, spp, seed + 17 * r) for r in range(PAIRED_CHECKS)])
    return gaps.mean(), gaps.std(ddof=1) / np.sqrt(len(gaps))


MAX_COMPONENTS = 3  # a parameter with more values (a bitmap) is probed as a whole
PAIRED_CHECKS = 12   # paired renders per loss gap (common random numbers)


def directions(latents: Sequence[Latent]) -> list[Direction]:
    """[(label, latent index, component or None for 'all values')]."""
    out: list[Direction] = []
    for i, lat in enumerate(latents):
        n = np.asarray(lat.init).size
        if n == 1:
            out.append((lat.name, i, 0))
        elif n <= MAX_COMPONENTS:
            out += [(f'{lat.name}[{"rgb"[c] if n == 3 else c}]', i, c) for c in range(n)]
        else:
            out.append((f'{lat.name} (all {n} values)', i, None))
    return out


def along(values: ArrayLike, c: Optional[int]) -> float:
    """A direction's component of a latent-sized array (c None: the sum of all)."""
    a = np.asarray(values, np.float64).ravel()
    return a.sum() if c is None else a[c]


def current_latents(prob: Problem) -> Latents:
    """The latents' values now (back from the first view's scene parameters)."""
    import drjit as dr
    current = {}
    for lat in prob.latents:
        v = type(lat.init)(np.array(prob.views[0][1][lat.key]))
        current[lat.key] = dr.log(dr.maximum(v, 1e-6)) if lat.kind == 'log' else v
    return current


def jacobians(prob: Problem, current: Latents, dirs: Sequence[Direction], spp: int,
              seed: int) -> Jacobians:
    """Per direction, per view: d render / d latent (forward-mode AD), weighted by the
    square root of the loss's per-pixel weight 1 / (target^2 + REL_EPS)."""
    latents = prob.latents
    weights = [1 / np.sqrt(np.square(np.array(t, np.float64)) + REL_EPS)
               for _, _, t in prob.views]
    jac = []
    for label, i, c in dirs:
        tangent = {}
        for j, lat in enumerate(latents):
            shape = np.asarray(lat.init).shape
            n = int(np.prod(shape))
            d = np.zeros(n, np.float32)
            if j == i:
                d = np.ones(n, np.float32) if c is None else np.eye(n, dtype=np.float32)[c]
            tangent[lat.key] = to_dr(lat, d.reshape(shape))
        jac.append([g * w for g, w in zip(prob.derivatives(current, tangent, spp, seed),
                                          weights)])
    prob.apply(current)
    return jac


def gauss_newton(jac_a: Jacobians, jac_b: Optional[Jacobians] = None) -> np.ndarray:
    """The Gauss-Newton curvature of the (view-averaged) loss from weighted Jacobians;
    with two independent estimates of them, from their product (unbiased: the noise of
    one Jacobian does not square into it)."""
    jac_b = jac_a if jac_b is None else jac_b
    k = len(jac_a)
    hess = np.zeros((k, k))
    for a in range(k):
        for b in range(a, k):
            hess[a, b] = hess[b, a] = np.mean([
                np.mean(ja * jb) + np.mean(jb_ * ja_)
                for ja, jb, ja_, jb_ in zip(jac_a[a], jac_b[b], jac_a[b], jac_b[a])])
    return hess
