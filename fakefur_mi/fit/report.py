"""The fit's report: what the target image(s) constrain, near the fitted values.

:func:`identifiability` measures, from the curvature of the loss and the noise of its
gradient, the standard deviation of each fitted value (:class:`Report`): the
optimiser's spread, the target's own noise and misfit, every other parameter free to
compensate; which parameters trade off; and which the target does not determine
(flat, a rival minimum, an end of the range, the albedo's clip), each with its reason.
"""

from __future__ import annotations

import time
from typing import Optional, Sequence, Union

import numpy as np

from .polish import POLISH_CONVERGED, Polished
from .probes import (along, current_latents, directions, gauss_newton, gradient_samples,
                     jacobians)
from .problem import Direction, Jacobians, Latent, Latents, Problem, REL_EPS, fakefur_prefixes
from .global_stage import GlobalStage


# A parameter whose 3-sigma uncertainty after the fit would exceed WEAK (relative for a
# log parameter, absolute otherwise) is weakly constrained; beyond UNDETERMINED the
# local curvature cannot say, and the report gives no number. Parameters trade off
# along a direction where the normalised Gauss-Newton curvature falls below
# 1 - TRADE_OFF (for two, a correlation of their curvatures beyond TRADE_OFF).
WEAK = {'log': 0.10, 'unit': 0.03, 'free': 0.05}
UNDETERMINED = {'log': np.log(2.0), 'unit': 0.5, 'free': 1.0}
TRADE_OFF = 0.95
GRADIENT_RENDERS = 8
BATCHES = 4         # batch means of the tail's iterates
BOUND_TOL = 1e-4    # a value this near an end of its range is on it
BOUND_CORRELATION = 0.2
ALBEDO_MARGIN = 0.02  # a hair albedo this near 1 is on the model's clip
BLOCK = 4           # pixels per side of the blocks whose residuals are summed


class Report:
    """What the target image(s) constrain, near the parameters it was measured at.

    ``sigma``: {label: standard deviation of the fitted value (relative for log
    parameters, absolute otherwise)}, the sum of three variances:

    - ``optimiser``: the spread of the averaged iterates: the larger of Polyak's
      H^-1 G H^-1 / n (G: the covariance of the tail's gradients) and the batch means of
      the tail's iterates (which see their correlation and any drift);
    - ``target``: the target's own noise and what the model cannot match, from the
      residuals of two independent renders at the fit (a sandwich estimate);
    - every other parameter free to compensate (the inverse of the full curvature).

    ``undetermined``: {label: why} for the directions the local curvature cannot
    measure (3 sigma beyond UNDETERMINED, or another minimum of the global stage that
    fits within noise), a value on its range's end or the albedo's clip;
    ``moving``: {label: m} for a fit still moving at its ceiling, its last step m sigma,
    whose interval is widened by m sigma; ``trade_offs``: [(parameter names, eigenvalue)] for the groups
    of parameters that trade off and leave one of them weakly constrained; ``weak``:
    labels whose 3 sigma exceed WEAK.
    """

    def __init__(self, sigma: dict[str, float], trade_offs: list[tuple[tuple[str, ...], float]],
                 weak: list[str], kinds: dict[str, str], averaged: int,
                 parts: Optional[dict[str, dict[str, float]]] = None,
                 undetermined: Optional[dict[str, str]] = None,
                 moving: Optional[dict[str, float]] = None) -> None:
        self.sigma, self.trade_offs, self.weak = sigma, trade_offs, weak
        self.kinds, self.averaged = kinds, averaged
        self.parts = parts or {}
        self.undetermined = undetermined or {}
        self.moving = moving or {}

    def _fmt(self, label: str, x: float) -> str:
        if self.kinds[label] == 'log':
            return f'{100 * x:.3g} %'
        return f'{x:.3g}'

    def interval(self, label: str, value: float) -> Optional[tuple[float, float]]:
        """The 3-sigma interval (lo, hi) of a fitted ``value`` (a parameter's value, not
        its latent), or None where the target does not determine it."""
        if label in self.undetermined:
            return None
        d = (3 + self.moving.get(label, 0.0)) * self.sigma[label]
        if self.kinds[label] == 'log':
            return value * np.exp(-d), value * np.exp(d)
        return value - d, value + d

    def lines(self) -> list[str]:
        out = []
        for label, s in self.sigma.items():
            if label in self.undetermined:
                out.append(f'{label}: not determined by the target '
                           f'({self.undetermined[label]})')
                continue
            if label in self.moving:
                m = self.moving[label]
                out.append(f'{label}: +-{self._fmt(label, (3 + m) * s)} (3 sigma and the '
                           f'{m:.0f} sigma its last step moved: still moving at the '
                           'ceiling of iterations; give more --iters)')
                continue
            out.append(f'{label}: +-{self._fmt(label, 3 * s)} (3 sigma)'
                       + ('  <- weakly constrained' if label in self.weak else ''))
        return out

    def warnings(self) -> list[str]:
        w = [' and '.join(f'"{n}"' for n in names) + f' trade off (curvature {lam:.2g} of '
             'its mean along a combination of them): the target constrains that '
             'combination, not each' for names, lam in self.trade_offs]
        w += [f'"{label}" is weakly constrained by the target: +-'
              f'{self._fmt(label, 3 * self.sigma[label])} (3 sigma) after averaging '
              f'{self.averaged} iterations; more views, lights or spp would pin it down'
              for label in self.weak if label not in self.undetermined]
        w += [f'"{label}" is not determined by the target ({why}); more views or lights '
              'would pin it down' for label, why in self.undetermined.items()]
        return w


def _block_sums(x: np.ndarray, block: int) -> np.ndarray:
    """Sum an (H, W, ...) array over block x block tiles (edges cropped)."""
    h, w = (x.shape[0] // block) * block, (x.shape[1] // block) * block
    x = x[:h, :w]
    return x.reshape(h // block, block, w // block, block, *x.shape[2:]).sum(axis=(1, 3))


def _target_gradient_cov(prob: Problem, jac: Jacobians, spp: int, seed: int) -> np.ndarray:
    """The covariance of the loss's gradient that the target's noise and the model's
    misfit cause, from the residuals of two independent renders a, b at the current
    parameters: per block of BLOCK x BLOCK pixels, s = sum w J r; cov = (2/N)^2 sum over
    blocks of s_a s_b^T (symmetrised, its negative part dropped). The product of the two
    renders' residuals cancels their own noise and keeps the target's and the misfit."""
    k = len(jac)
    cov = np.zeros((k, k))
    for v, (scene, params, target) in enumerate(prob.views):
        t = np.array(target, np.float64)
        sw = 1.0 / np.sqrt(t * t + REL_EPS)  # jac carries the other sqrt(w)
        ra = (prob.image(v, spp, seed + 31 * v + 1) - t[..., :3]) * sw[..., :3]
        rb = (prob.image(v, spp, seed + 31 * v + 2) - t[..., :3]) * sw[..., :3]
        n = t[..., :3].size
        sa = np.stack([_block_sums(jac[j][v][..., :3] * ra, BLOCK).sum(-1) for j in range(k)])
        sb = np.stack([_block_sums(jac[j][v][..., :3] * rb, BLOCK).sum(-1) for j in range(k)])
        sa, sb = sa.reshape(k, -1), sb.reshape(k, -1)
        c = (sa @ sb.T + sb @ sa.T) / 2 * (2.0 / n) ** 2
        cov += c / len(prob.views) ** 2
    w, vecs = np.linalg.eigh(cov)
    return (vecs * np.maximum(w, 0)) @ vecs.T


def _batch_means_cov(tail: Sequence[Latents], dirs: Sequence[Direction],
                     latents: Sequence[Latent]) -> Optional[np.ndarray]:
    """The covariance of the tail's mean from BATCHES batch means of its iterates."""
    x = np.array([[along(t[latents[i].key], c) for _, i, c in dirs] for t in tail])
    nb = min(BATCHES, len(x) // 2)
    if nb < 2:
        return None
    means = np.array([b.mean(axis=0) for b in np.array_split(x, nb)])
    return np.atleast_2d(np.cov(means.T)) / nb


def _clipped_albedo(prob: Problem, dirs: Sequence[Direction]) -> dict[str, str]:
    """{label: why} for the fitted parameters of a coat whose hair albedo
    (kd C_h + ks C_p) (rho_r + rho_t) / 2 reaches 1 - ALBEDO_MARGIN in a channel (the
    constants of the first view's fakefur BSDFs): the multiple-scattering chain clips it
    there (docs/MODEL.md), so the loss has a kink and the image barely responds to that
    channel's colour; no local curvature says where such a coat lies."""
    params = prob.views[0][1]
    out: dict[str, str] = {}

    def const(prefix: str, name: str,
              default: Optional[float]) -> Union[np.ndarray, float, None]:
        key = f'{prefix}.{name}.value'
        if key not in params.keys():
            return None if f'{prefix}.{name}.data' in params.keys() else default
        v = np.asarray(params[key], np.float64).ravel()
        return np.repeat(v, 3) if v.size == 1 else v[:3]

    for prefix in fakefur_prefixes(params):
        got = [const(prefix, n, d) for n, d in (('hair_color', None), ('kd', 0.5),
                                                 ('ks', 0.5), ('specular_color', 1.0),
                                                 ('reflect', 1.0), ('transmit', 1.0))]
        if any(g is None for g in got):
            continue  # a texture: no one albedo to check
        c, kd, ks, cp, rr, rt = (np.asarray(g, np.float64) for g in got)
        albedo = (c * kd + cp * ks) * 0.5 * (rr + rt)
        for ch in np.nonzero(albedo >= 1.0 - ALBEDO_MARGIN)[0]:
            why = (f'the hair\'s albedo kd C_h + ks C_p reaches 1 in {"rgb"[ch]} '
                   f'({albedo[ch]:.2f}), where the model clips it')
            for label, i, c_ in dirs:
                name = prob.latents[i].name
                grey = np.asarray(prob.latents[i].init).size == 1
                if (name == 'hair_color' and c_ == ch) or name in ('kd', 'ks') or (
                        name == 'specular_color' and (grey or c_ == ch)):
                    out.setdefault(label, why)
    return out


def identifiability(prob: Problem, spp: int, seed: int, averaged: Optional[int] = None,
                    tail: Optional[Sequence[Latents]] = None,
                    grads: Optional[Sequence[Latents]] = None,
                    stage: Optional[GlobalStage] = None,
                    polished: Optional[Polished] = None) -> Report:
    """What the target constrains at the current parameters (a Report).

    H: the Gauss-Newton curvature of the loss, from two independent forward-mode
    Jacobians of the render at the fit's spp. G: the covariance of the loss's gradient
    at the fit's spp, from the tail's gradients ``grads`` where the fit gives them (no
    renders), else from GRADIENT_RENDERS backward passes. ``tail``: the iterates that
    were averaged (their batch means). ``stage``: the global stage, whose rival minima
    make a parameter undetermined. The target's noise and the misfit come from two
    renders at 4x the spp (_target_gradient_cov).
    """
    latents = prob.latents
    averaged = averaged or 1
    current = current_latents(prob)
    dirs = directions(latents)
    k = len(dirs)
    if polished is not None:  # its curvature, and its gradients moved to the fit
        jac_a, jac_b, hess = polished.jac_a, polished.jac_b, polished.hess
    else:
        jac_a = jacobians(prob, current, dirs, spp, seed)
        jac_b = jacobians(prob, current, dirs, spp, seed + 5003)
        hess = gauss_newton(jac_a, jac_b)
    if polished is not None:
        g = polished.grads
        averaged = len(g)
    elif grads and len(grads) > 2:
        g = np.array([[along(gr[latents[i].key], c) for _, i, c in dirs] for gr in grads])
    else:  # the gradient's noise at the fit's spp, measured here
        g = gradient_samples(prob, {k: np.array(v) for k, v in current.items()}, dirs, spp,
                              seed, GRADIENT_RENDERS)
        prob.apply(current)
    gcov = np.atleast_2d(np.cov(g.T))
    diag = np.maximum(np.diag(hess), 1e-30)
    # H regularised, so that a direction the target does not see comes out unbounded
    hinv = np.linalg.pinv(hess + np.eye(k) * 1e-9 * diag.max())
    optimiser = np.diag(hinv @ gcov @ hinv) / averaged
    if tail is not None and (polished is None or not polished.kept):
        bm = _batch_means_cov(tail, dirs, latents)
        if bm is not None:
            optimiser = np.maximum(optimiser, np.diag(bm))
    jac = [[(a + b) / 2 for a, b in zip(ja, jb)] for ja, jb in zip(jac_a, jac_b)]
    t0 = time.perf_counter()
    target = np.diag(hinv @ _target_gradient_cov(prob, jac, spp * 4, seed + 7) @ hinv)
    prob.timings['residuals'] = time.perf_counter() - t0
    var = optimiser + np.maximum(target, 0)
    sigma = {label: float(np.sqrt(max(var[j], 0.0))) for j, (label, _, _) in enumerate(dirs)}
    parts = {label: dict(optimiser=float(np.sqrt(max(optimiser[j], 0))),
                         target=float(np.sqrt(max(target[j], 0))))
             for j, (label, _, _) in enumerate(dirs)}
    # trade-offs: directions along which the normalised curvature nearly vanishes (for
    # two parameters, an eigenvalue 1 - |correlation|); the parameters that make one up
    norm = hess / np.sqrt(np.outer(diag, diag))
    evals, evecs = np.linalg.eigh(norm)
    groups = []
    for lam, vecs in zip(evals, evecs.T):
        if lam > 1 - TRADE_OFF:
            continue
        members = []
        for member in np.nonzero(np.abs(vecs) > 0.2)[0]:
            name = latents[dirs[member][1]].name
            if name not in members:
                members.append(name)
        if len(members) > 1:
            groups.append((tuple(members), float(lam)))
    kinds = {label: latents[i].kind for label, i, _ in dirs}
    weak = [label for label in sigma if 3 * sigma[label] > WEAK[kinds[label]]]
    undetermined: dict[str, str] = {}
    for j, (label, i, _) in enumerate(dirs):
        if not np.isfinite(sigma[label]) or 3 * sigma[label] > UNDETERMINED[kinds[label]]:
            undetermined[label] = ('the loss is flat along it: 3 sigma would be '
                                   + Report({}, [], [], kinds, 0)._fmt(label, 3 * sigma[label]))
        elif stage is not None and stage.rivals.get(latents[i].name):
            got = ', '.join(f'{x:.3g}' for x in
                            stage.rival_values(latents[i].name, latents[i].key)[:3])
            undetermined[label] = (f'the global stage found other minima, at {got}, that '
                                   'fit within noise')
    # a value on the end of its range (where the fit clamps it) has no symmetric
    # interval, and the parameters that its clamp holds back with it have none either
    cur = {lat.key: np.asarray(current[lat.key], np.float64).ravel() for lat in latents}
    corr = hinv / np.sqrt(np.outer(np.maximum(np.diag(hinv), 1e-300),
                                   np.maximum(np.diag(hinv), 1e-300)))
    for j, (label, i, c) in enumerate(dirs):
        lat = latents[i]
        if c is None or lat.kind == 'log':
            continue
        x = cur[lat.key][c]
        end = next((b for b in (lat.lo, lat.hi) if b is not None and abs(x - b) < BOUND_TOL),
                   None)
        if end is None:
            continue
        undetermined.setdefault(label, f'at the end of its range ({end:g})')
        for m, (other, _, _) in enumerate(dirs):
            if m != j and abs(corr[j, m]) > BOUND_CORRELATION:
                undetermined.setdefault(other, f'it trades off with {label}, which is at '
                                               f'the end of its range ({end:g})')
    # still moving at the extension's ceiling: the interval it has, widened by the last
    # step's move (not "not determined": the target does tell, the fit had not arrived)
    moving = {}
    if polished is not None and polished.kept and polished.moved > POLISH_CONVERGED:
        moving = {label: m for label, m in polished.moved_by.items()
                  if m > POLISH_CONVERGED}
    clipped = _clipped_albedo(prob, dirs)
    for j, (label, _, _) in enumerate(dirs):
        if label not in clipped:
            continue
        undetermined.setdefault(label, clipped[label])
        for m, (other, _, _) in enumerate(dirs):  # and what trades off with it
            if m != j and abs(corr[j, m]) > BOUND_CORRELATION:
                undetermined.setdefault(other, f'it trades off with {label}: '
                                               + clipped[label])
    # a trade-off matters where it leaves a parameter weakly constrained
    weak_names = {latents[i].name for label, i, _ in dirs if label in weak}
    groups = [g for g in groups if weak_names & set(g[0])]
    return Report(sigma, groups, weak, kinds, averaged, parts, undetermined,
                  {k: m for k, m in moving.items() if k not in undetermined})
