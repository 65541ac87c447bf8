"""The fit's polish: a Gauss-Newton step from the averaged tail of the loop.

In a flat valley (a colour trading off against ks and the exponent) Adam creeps, and
its noisy loss stops falling long before it arrives. :func:`polish_step` takes the
Gauss-Newton step from the tail's mean, clipped to TRUST and kept only where its loss
is not worse beyond its noise; how far it moved (in standard deviations of its noise)
says whether the fit had arrived or goes on (:func:`extension`, the rounds past
--iters).
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np

from .loop import PLATEAU_WINDOW
from .probes import (as_dirs, directions, gauss_newton, gradient_samples, jacobians,
                     paired_loss_gap, to_dr)
from .problem import Direction, Jacobians, Latents, Problem


# In a flat valley (a colour trading off against ks and the exponent) Adam creeps, and
# its noisy loss stops falling long before it arrives. The polish takes the Gauss-Newton
# step theta - H^-1 g from the tail's mean: g is the tail's mean gradient, each moved to
# the mean by H as the quadratic model says (POLISH_RENDERS fresh ones where there is no
# tail). Steps are clipped to TRUST (latent units) per component, and the step is kept
# only where its loss is not worse than the mean's by POLISH_SIGMAS standard errors
# (common random numbers, PAIRED_CHECKS (probes.py) paired renders at 2x the spp: 3 gave the
# standard error 2 degrees of freedom, and on the scan a good step was thrown away;
# each is a frozen replay now).
POLISH_RENDERS = 8
# a kept step that moved a parameter by more than POLISH_CONVERGED standard deviations of
# its noise says the fit was still on its way: Adam goes on from there (its learning
# rate from ROUND_LR of the first's), MAX_ROUNDS runs at most within --iters
POLISH_CONVERGED = 3.0
ROUND_LR = 0.5
MAX_ROUNDS = 3
# Past --iters: a fit still moving when its iterations are spent goes on, a round of
# EXTEND_ROUND of them at a time, up to a ceiling of EXTEND_MAX x --iters more in all
# that scales with what is left to gain: the last kept step's move, in units of
# POLISH_CONVERGED, less the one that counts as arrived (4.5 sigma: half --iters more).
# At the ceiling the report gives the interval it has, saying the fit was still moving.
EXTEND_ROUND = 0.5
EXTEND_MAX = 2.0
POLISH_SIGMAS = 2.0
TRUST = {'log': np.log(2.0), 'unit': 0.25, 'free': 0.5}


def extension(iters: int, extended: int, moved: float) -> int:
    """The iterations a fit still moving by ``moved`` sigma goes on for after ``iters``
    and ``extended`` more (0 at the ceiling; see EXTEND_*)."""
    ceiling = int(iters * min(EXTEND_MAX, moved / POLISH_CONVERGED - 1.0))
    more = min(max(int(iters * EXTEND_ROUND), 2 * PLATEAU_WINDOW), ceiling - extended)
    return more if more >= PLATEAU_WINDOW else 0


class Polished:
    """What the polish measured at the fitted values: the curvature (``jac_a``,
    ``jac_b``: two independent weighted Jacobians; ``hess``), the gradient samples
    moved there (``grads``: (n, k) along the report's directions), whether its steps
    were kept (``kept``), and its time (``seconds``, ``curvature_seconds`` of it for
    the Jacobians, which the report reuses)."""

    def __init__(self, dirs: list[Direction], jac_a: Jacobians, jac_b: Jacobians,
                 hess: np.ndarray, grads: np.ndarray, kept: bool, seconds: float,
                 curvature_seconds: float) -> None:
        self.dirs, self.jac_a, self.jac_b, self.hess = dirs, jac_a, jac_b, hess
        self.grads, self.kept = grads, kept
        self.seconds, self.curvature_seconds = seconds, curvature_seconds
        # how far the step went, in sigma of its noise (per direction, the largest),
        # and the points it went between (set by polish_step)
        self.moved_by: dict[str, float] = {}
        self.moved = 0.0
        self.points: dict[str, Any] = {}


def newton_step(prob: Problem, at: Latents, dirs: Sequence[Direction], hess: np.ndarray,
                g: np.ndarray) -> Latents:
    """``at`` moved by the Gauss-Newton step -H^-1 g over the directions that are one
    component each (a bitmap's 'all values' direction stays), clipped and projected."""
    latents = prob.latents
    idx = [j for j, (_, _, c) in enumerate(dirs) if c is not None]
    out = {k: np.array(v, np.float64) for k, v in at.items()}
    if not idx:
        return out
    h = hess[np.ix_(idx, idx)]
    step = -np.linalg.pinv(h, rcond=1e-6) @ g[idx]
    for j, d in zip(idx, step):
        _, i, c = dirs[j]
        lat = latents[i]
        lim = TRUST[lat.kind]
        flat = out[lat.key].reshape(-1)
        flat[c] += float(np.clip(d, -lim, lim))
        out[lat.key] = flat.reshape(out[lat.key].shape)
    for lat in latents:
        out[lat.key] = np.array(lat.project(to_dr(lat, out[lat.key])))
    return out


def polish_step(prob: Problem, mean: Latents, tail: Sequence[Latents],
                grads: Sequence[Latents], spp: int, seed: int) -> tuple[Latents, Polished]:
    """A Gauss-Newton step from the tail's mean (see TRUST and POLISH_*). Returns the
    latents (key -> Dr.Jit array) and a Polished."""
    t0 = time.perf_counter()
    latents = prob.latents
    dirs = directions(latents)
    at = {k: np.array(v, np.float64) for k, v in mean.items()}
    jac_a = jacobians(prob, mean, dirs, spp, seed)
    prob.timings['jacobian_a'] = time.perf_counter() - t0
    jac_b = jacobians(prob, mean, dirs, spp, seed + 5003)
    hess = gauss_newton(jac_a, jac_b)
    t_curv = time.perf_counter() - t0
    prob.timings['jacobians'] = t_curv
    x0 = as_dirs(at, dirs, latents)
    if len(grads) > 2:  # the tail's gradients, each moved to the mean by the quadratic model
        samples = np.array([as_dirs(g, dirs, latents) - hess @ (as_dirs(t, dirs, latents) - x0)
                            for g, t in zip(grads, tail)])
    else:
        samples = gradient_samples(prob, at, dirs, spp, seed + 77, POLISH_RENDERS)
    step = newton_step(prob, at, dirs, hess, samples.mean(axis=0))
    t1 = time.perf_counter()
    gap, se = paired_loss_gap(prob, at, step, spp * 2, seed + 991)
    prob.timings['polish_check'] = time.perf_counter() - t1
    kept = bool(gap <= POLISH_SIGMAS * se)
    result = step if kept else at
    out = {lat.key: to_dr(lat, result[lat.key]) for lat in latents}
    prob.apply(out)
    pol = Polished(dirs, jac_a, jac_b, hess, samples, kept, time.perf_counter() - t0, t_curv)
    # how far the step went, in standard deviations of its own noise, per direction
    hinv = np.linalg.pinv(hess, rcond=1e-6)
    sd = np.sqrt(np.maximum(np.diag(hinv @ np.atleast_2d(np.cov(samples.T)) @ hinv), 0)
                 / max(len(samples), 1))
    moved = np.abs(as_dirs(step, dirs, latents) - x0) / np.maximum(sd, 1e-30)
    pol.moved_by = {label: float(m) for (label, _, c), m in zip(dirs, moved) if c is not None}
    pol.moved = max(pol.moved_by.values(), default=0.0)
    pol.points = dict(mean=x0, step=as_dirs(step, dirs, latents), gap=(gap, se))
    return out, pol
