"""The fit's loop: Adam on the latents, the learning rate's schedule, the plateau rule.

:func:`local_stage` runs Mitsuba's Adam from a start: the learning rate (per kind of
latent, LR_SCALE) falls along a cosine to FINAL_LR of itself; once the loss stops
falling beyond its noise (:func:`plateau`) the run goes straight to its tail, whose
iterates are averaged (Polyak averaging, the last AVERAGE_TAIL of the iterations at
most). Each step keeps every latent in its range (:meth:`Latent.project`).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence, TYPE_CHECKING, TypeVar

import numpy as np

from ..scene import Progress
from .problem import Latent, Latents, Problem

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi

T = TypeVar('T')


# Adam's learning rate, per kind of latent, as a multiple of the one asked for: a log
# parameter's step is relative, and one unit of it is a factor e, so it takes larger
# steps than a colour's absolute ones.
LR_SCALE = {'log': 2.0, 'unit': 1.0, 'free': 1.0}
# The result is the mean of the iterates over this last fraction of the iterations
# (Polyak averaging), while the learning rate falls to a tenth along a cosine.
AVERAGE_TAIL = 0.25
FINAL_LR = 0.1
# The stopping rule: every max(PLATEAU_WINDOW, iters / 12) iterations the mean loss of
# the last window is compared with the window before; once it is not lower by
# PLATEAU_SIGMAS standard errors, the fit averages its tail and stops.
PLATEAU_WINDOW = 10
PLATEAU_SIGMAS = 2.0


def adam(prob: Problem, lr: float, start: Latents) -> mi.ad.Adam:
    """Mitsuba's Adam over the problem's latents, started at ``start`` (key -> value)."""
    import mitsuba as mi
    opt = mi.ad.Adam(lr=lr)
    for lat in prob.latents:
        opt[lat.key] = type(lat.init)(start[lat.key])
    return opt


def adam_step(prob: Problem, opt: mi.ad.Adam, latents: Sequence[Latent], spp: int,
              seed: int) -> tuple[float, dict[str, np.ndarray]]:
    """One Adam step: render, backpropagate, step, keep every latent in its range.
    Returns the loss and the gradient (key -> numpy) the step took."""
    import drjit as dr
    loss, g = prob.gradient({lat.key: opt[lat.key] for lat in latents}, spp, seed)
    grad = {}
    for lat in latents:
        dr.set_grad(opt[lat.key], g[lat.key])
        grad[lat.key] = np.array(g[lat.key], np.float64)
    opt.step()
    for lat in latents:
        opt[lat.key] = lat.project(opt[lat.key])
    return float(np.array(loss).ravel()[0]), grad


def plateau(losses: Sequence[float], window: int) -> bool:
    """Whether the loss has stopped falling beyond its noise: the mean of the last
    ``window`` losses is not below that of the ``window`` before by PLATEAU_SIGMAS
    standard errors of their difference."""
    if len(losses) < 2 * window:
        return False
    a, b = np.asarray(losses[-2 * window:-window]), np.asarray(losses[-window:])
    se = np.sqrt(a.var(ddof=1) / window + b.var(ddof=1) / window)
    return a.mean() - b.mean() < PLATEAU_SIGMAS * se


def guarded(stop: Optional[Callable[[], bool]], fn: Callable[..., T],
            *args: Any) -> tuple[Optional[T], bool]:
    """(fn(*args), False), or (None, True) where it was interrupted: Ctrl-C, or an
    exception (a render cancelled by Ctrl-C) after which ``stop()`` says to end."""
    try:
        return fn(*args), False
    except KeyboardInterrupt:
        return None, True
    except Exception:
        if stop is None or not stop():
            raise
        return None, True


def local_stage(prob: Problem, start: Latents, iters: int, base_lr: Mapping[str, float],
                spp: int, seed: int, stop: Optional[Callable[[], bool]],
                bar: Optional[Progress], top: float = 1.0,
                plateau_stop: bool = True) -> dict[str, Any]:
    """Adam from ``start`` for at most ``iters`` iterations: the learning rate (``top``
    times ``base_lr``) falls along a cosine to FINAL_LR over ``iters``; once the loss
    stops falling beyond its noise (plateau) the run goes straight to its tail, where
    the rate falls to FINAL_LR, the last AVERAGE_TAIL of the iterations at most.
    Returns its losses, the tail's iterates and gradients, the last iterate, where the
    plateau was found, and whether it was interrupted."""
    latents = prob.latents
    opt = adam(prob, 1.0, start)
    losses, tail, grads = [], [], []
    tail_from, end = max(int(iters * (1 - AVERAGE_TAIL)), 0), iters
    window = max(PLATEAU_WINDOW, iters // 12)
    plateau_at, interrupted = None, False
    recent = {k: np.array(v) for k, v in start.items()}

    def cosine(i: int, hi: float) -> float:
        return FINAL_LR + (hi - FINAL_LR) * 0.5 * (1 + np.cos(np.pi * i / max(iters - 1, 1)))

    it = 0
    while it < end and not interrupted:
        if it < tail_from:
            scale = cosine(it, top)
        else:  # the tail: from where the schedule stood down to FINAL_LR
            frac = (it - tail_from) / max(end - tail_from - 1, 1)
            scale = FINAL_LR + (cosine(tail_from, top) - FINAL_LR) * 0.5 * (
                1 + np.cos(np.pi * frac))
        opt.set_learning_rate({k: v * scale for k, v in base_lr.items()})
        got, interrupted = guarded(stop, adam_step, prob, opt, latents, spp, seed + it)
        if interrupted or got is None:
            break
        value, grad = got
        snapshot = {lat.key: np.array(opt[lat.key]) for lat in latents}
        losses.append(value)
        recent = snapshot
        if it >= tail_from:
            tail.append(snapshot)
            grads.append(grad)
        elif plateau_stop and (it + 1) % window == 0 and plateau(losses, window):
            # the loss no longer falls: average from here, over a quarter of the iterations
            plateau_at = it + 1
            tail_from = it + 1
            end = min(iters, tail_from + max(window, iters - int(iters * (1 - AVERAGE_TAIL))))
        it += 1
        if bar:
            try:
                bar.label = f'fit loss {losses[-1]:.4g}'
                bar.step()
            except KeyboardInterrupt:
                interrupted = True
                break
    return dict(losses=losses, tail=tail, grads=grads, recent=recent, plateau_at=plateau_at,
                interrupted=interrupted, window=window, tail_from=tail_from)
