"""The fit's global stage: short fits from a grid of starts on a log scale.

A scalar log parameter (the exponent, the density) can have more than one minimum in
reach of its start. :func:`global_stage` runs GLOBAL_ITERS Adam steps from each start
of :func:`log_grid`, at a low resolution and spp, compares where they ended with
common random numbers, and goes on from the best; another start that ended elsewhere
within noise is a rival minimum (:class:`GlobalStage`), kept if it still fits at full
resolution against the fit (:func:`confirm_rivals`).
"""

from __future__ import annotations

import time
from typing import Any, Optional

import numpy as np

from .loop import LR_SCALE, adam, adam_step
from .probes import paired_loss_gap, primal_loss
from .problem import Latent, Latents, Problem


# The global stage: starts at the start value times GLOBAL_STEP ** k (k = -2 .. 2 for
# one log parameter), GLOBAL_ITERS Adam steps each (learning rate x GLOBAL_LR) at
# GLOBAL_SPP, the films shrunk by up to COARSE_FACTOR (no fewer than COARSE_MIN pixels
# across). The ends are compared by GLOBAL_CHECKS renders each at GLOBAL_CHECK_SPP with
# common random numbers; another start that ends a factor GLOBAL_DISTINCT away, within
# GLOBAL_SIGMAS standard errors of the best loss, is a rival minimum.
GLOBAL_STEP = 3.0
GLOBAL_STARTS = 5
GLOBAL_ITERS = 8
GLOBAL_LR = 2.0
GLOBAL_SPP = 4
GLOBAL_DISTINCT = 1.5
GLOBAL_SIGMAS = 2.0
GLOBAL_CHECKS = 4       # the ends' losses: renders each, common random numbers
GLOBAL_CHECK_SPP = 16


def log_grid(prob: Problem) -> tuple[list[Latent], list[tuple[float, ...]]]:
    """The global stage's starts: each scalar log parameter (the exponent, the density)
    at its start value times GLOBAL_STEP ** k, as a grid over all of them (at most
    GLOBAL_STARTS points: fewer steps each where several are fitted)."""
    import itertools
    logs = [lat for lat in prob.latents if lat.kind == 'log' and np.asarray(lat.init).size == 1]
    if not logs:
        return logs, []
    half = 2
    while (2 * half + 1) ** len(logs) > GLOBAL_STARTS and half > 1:
        half -= 1
    steps = [k * np.log(GLOBAL_STEP) * (2 / half) ** 0.5 for k in range(-half, half + 1)]
    grid = list(itertools.product(steps, repeat=len(logs)))
    if len(grid) > GLOBAL_STARTS:  # keep the start and an even spread of the rest
        keep = np.linspace(0, len(grid) - 1, GLOBAL_STARTS).round().astype(int)
        grid = [grid[i] for i in keep]
    return logs, grid


class GlobalStage:
    """What the coarse multi-start found: per start (``starts``), its log parameters'
    start values (latent), the latents it ended at, its loss there and its gap to the
    best's; the best start; ``rivals``: {log parameter name: [start index]} for the starts
    that ended further than a factor GLOBAL_DISTINCT away from the best in it, at a loss
    within noise of the best's (``confirm_rivals`` keeps those that hold at full
    resolution against the fit)."""

    def __init__(self, names: list[str], starts: list[dict[str, Any]], best: int,
                 rivals: dict[str, list[int]], seconds: float, factor: int) -> None:
        self.names, self.starts, self.best = names, starts, best
        self.rivals, self.seconds, self.factor = rivals, seconds, factor

    def rival_values(self, name: str, key: str) -> list[float]:
        """The values (not latents) of parameter ``name`` (scene key ``key``) at its rivals."""
        return sorted(float(np.exp(np.asarray(self.starts[g]['values'][key]).ravel()[0]))
                      for g in self.rivals.get(name, []))


def confirm_rivals(prob: Problem, stage: GlobalStage, fitted: Latents, spp: int,
                   seed: int) -> None:
    """Keep the rivals whose ends, at full resolution, fit the target within
    GLOBAL_SIGMAS standard errors of the fitted latents (common random numbers)."""
    at = {k: np.array(v, np.float64) for k, v in fitted.items()}
    kept: dict[str, list[int]] = {}
    for name, starts in stage.rivals.items():
        for g in starts:
            gap, se = paired_loss_gap(prob, at, stage.starts[g]['values'], spp, seed)
            if gap <= GLOBAL_SIGMAS * se:
                kept.setdefault(name, []).append(g)
    stage.rivals = kept
    prob.apply(fitted)


def global_stage(prob: Problem, lr: float, seed: int) -> tuple[Latents, Optional[GlobalStage]]:
    """Multi-start on a log scale, at low resolution and spp: from every point of
    log_grid, GLOBAL_ITERS Adam steps of all the parameters (the others from their
    start values); returns the latents of the start that ended lowest, and a
    GlobalStage saying what each start found."""
    t0 = time.perf_counter()
    logs, grid = log_grid(prob)
    latents = prob.latents
    base = {lat.key: np.array(lat.init) for lat in latents}
    if not grid:
        return base, None
    f = prob.coarse_factor()
    spp = GLOBAL_SPP if f > 1 else 1
    prob.set_resolution(f)
    starts: list[dict[str, Any]] = []
    try:
        for g, offsets in enumerate(grid):
            start = dict(base)
            for lat, off in zip(logs, offsets):
                start[lat.key] = np.array(lat.init) + off
            opt = adam(prob, lr, start)
            for lat in latents:
                opt.set_learning_rate({lat.key: lr * LR_SCALE[lat.kind] * GLOBAL_LR})
            losses = [adam_step(prob, opt, latents, spp, seed + 7 + 131 * g + it)[0]
                      for it in range(GLOBAL_ITERS)]
            starts.append(dict(values={lat.key: np.array(opt[lat.key]) for lat in latents},
                               start=[float(np.asarray(start[lat.key]).ravel()[0])
                                      for lat in logs], steps=losses))
        # the ends compared with common random numbers: the short fits' own losses are
        # too noisy to tell the starts apart
        prob.timings['stage_steps'] = time.perf_counter() - t0
        checks = np.array([[primal_loss(prob, s['values'], GLOBAL_CHECK_SPP,
                                         seed + 3 + 57 * r) for r in range(GLOBAL_CHECKS)]
                           for s in starts])
    finally:
        prob.set_resolution(1)
    best = int(np.argmin(checks.mean(axis=1)))
    b = starts[best]
    rivals: dict[str, list[int]] = {}
    for g, other in enumerate(starts):
        other['loss'] = float(checks[g].mean())
        gap = checks[g] - checks[best]
        other['gap'] = (float(gap.mean()), float(gap.std(ddof=1) / np.sqrt(gap.size)))
        if g == best or gap.mean() > GLOBAL_SIGMAS * other['gap'][1]:
            continue
        for lat in logs:
            mine = float(np.asarray(b['values'][lat.key]).ravel()[0])
            theirs = float(np.asarray(other['values'][lat.key]).ravel()[0])
            if abs(theirs - mine) > np.log(GLOBAL_DISTINCT):
                rivals.setdefault(lat.name, []).append(g)
    stage = GlobalStage([lat.name for lat in logs], starts, best, rivals,
                        time.perf_counter() - t0, f)
    return b['values'], stage
