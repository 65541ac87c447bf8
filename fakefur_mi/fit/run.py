"""A whole fit: its options, its stages in order, and what it found.

:func:`fit_scene` runs the stages on loaded scenes, :func:`fit` on an XML scene file:
the global stage (fakefur_mi/fit/global_stage.py), the loop (loop.py), the polish
(polish.py) and its rounds, the rivals' check, and the report (report.py); what they
take is one :class:`FitOptions`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Mapping, Optional, Sequence, Union

import numpy as np

from ..scene import Progress, SceneError, load_scene
from .global_stage import GlobalStage, confirm_rivals, global_stage
from .loop import AVERAGE_TAIL, LR_SCALE, PLATEAU_WINDOW, guarded, local_stage, plateau
from .polish import MAX_ROUNDS, POLISH_CONVERGED, ROUND_LR, Polished, extension, polish_step
from .problem import FitError, Problem, as_list, check_ad_variant, load_target
from .report import Report, identifiability

Target = Union[str, np.ndarray]  # a target image: a path (EXR, PNG) or linear RGB (H, W, 3)


@dataclass
class FitOptions:
    """How a fit runs (``fakefur fit``'s options). ``iters``: Adam's iterations (a fit
    still moving when they are spent goes on, at most EXTEND_MAX x more); ``spp`` per
    render; ``lr``: Adam's learning rate (per kind of parameter, LR_SCALE); ``seed``;
    ``progress``: a progress bar on stderr; ``stop()``: asked after an exception (e.g.
    the render cancelled by Ctrl-C): if it says so, the fit ends early with the best
    parameters so far; ``report``: measure what the target constrains at the fitted
    values (``'both'``: also at the start); ``global_search``: the global stage where a
    scalar log parameter is fitted; ``polish``: the Gauss-Newton polish and its rounds;
    ``plateau_stop``: stop the loop once the loss no longer falls beyond its noise
    (False: every iteration, as the fit ran before issue 33; benchmarks/fit_calibration.py
    times both)."""
    iters: int = 100
    spp: int = 8
    lr: float = 0.05
    seed: int = 0
    progress: bool = True
    stop: Optional[Callable[[], bool]] = None
    report: Union[bool, Literal['both']] = False
    global_search: bool = True
    polish: bool = True
    plateau_stop: bool = True

    def check(self) -> None:
        """Raise FitError (one line) for iterations or samples below one."""
        if self.iters < 1 or self.spp < 1:
            raise FitError(f'iters and spp must be >= 1, got {self.iters} and {self.spp}')


@dataclass
class FitResult:
    """What a fit found.

    ``values``: scene key -> fitted value (numpy); ``keys``: [(name, key)];
    ``losses``: the loss per iteration; ``seconds``: the fit's time (the report's
    apart, ``report_seconds``); ``start_img`` / ``fit_img`` / ``target``: the first
    view's images; ``scene_path``: the XML scene (fit) or None (fit_scene);
    ``interrupted``: stopped early (Ctrl-C), the values being the best so far;
    ``before`` / ``after``: the identifiability report (:func:`identifiability`) at the
    start and at the fitted values, where asked for; ``stage``: the global stage's
    GlobalStage, or None; ``polished``: the last polish's Polished, or None;
    ``converged``: the loss had stopped falling beyond its noise, or the polish's last
    step stayed within it; ``plateau_at``: the iteration where the loop found its
    plateau; ``rounds``: polish rounds; ``extended``: iterations past ``iters``;
    ``timings``: seconds of the fit's parts (loop, stage_steps, jacobians, ...).
    """
    values: dict[str, np.ndarray]
    losses: list[float]
    seconds: float
    start_img: np.ndarray
    fit_img: np.ndarray
    target: np.ndarray
    scene_path: Optional[str]
    keys: list[tuple[str, str]]
    interrupted: bool = False
    before: Optional[Report] = None
    after: Optional[Report] = None
    stage: Optional[GlobalStage] = None
    polished: Optional[Polished] = None
    report_seconds: float = 0.0
    converged: bool = False
    plateau_at: Optional[int] = None
    rounds: int = 0
    extended: int = 0
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def iterations(self) -> int:
        """The iterations the fit ran (``len(losses)``)."""
        return len(self.losses)


def fit(scene_path: str, target: Union[Target, Sequence[Target]], names: Sequence[str],
        options: Optional[FitOptions] = None, defines: Optional[Mapping[str, str]] = None,
        views: Optional[Sequence[Mapping[str, str]]] = None) -> FitResult:
    """Fit fakefur parameters ``names`` of the XML scene to ``target``.

    ``target`` is a path or an array, or a list of them: one per view. ``defines``
    (name -> value) are the scene's ``-D``; ``views`` a list of defines per view, on
    top of them (e.g. another sensor or light direction that the scene declares with
    ``<default>``); all views share the fitted parameters. The active variant must be
    an AD RGB one. Returns a FitResult whose ``values`` maps each scene key to its
    fitted value (numpy).
    """
    options = options or FitOptions()
    check_ad_variant()
    if not scene_path.endswith('.xml'):
        raise FitError(f'scene "{scene_path}" must be an XML scene (the fit is written '
                       'back as XML)')
    targets = [load_target(t) if isinstance(t, str) else np.asarray(t, np.float64)
               for t in as_list(target)]
    views = views or [{}] * len(targets)
    if len(views) != len(targets):
        raise FitError(f'{len(targets)} targets but {len(views)} views: give one view per '
                       'target')
    scenes = []
    for v in views:
        try:
            scenes.append(load_scene(scene_path, dict(defines or {}, **v)))
        except SceneError as e:
            raise FitError(str(e)) from None
    result = fit_scene(scenes, targets, names, options)
    result.scene_path = scene_path
    return result


def fit_scene(scene: Union[Any, Sequence[Any]], target: Union[np.ndarray, Sequence[np.ndarray]],
              names: Sequence[str], options: Optional[FitOptions] = None) -> FitResult:
    """Fit fakefur parameters ``names`` of loaded scene(s) to linear RGB image(s).

    ``scene`` and ``target`` may be lists (one per view). Two stages:

    - global (``global_search``, where a scalar log parameter such as the exponent or
      the density is fitted): short fits from a grid of its values on a log scale, at
      low resolution and spp (global_stage); the best start goes on;
    - local: Adam, with a learning rate per kind of parameter (LR_SCALE) falling along
      a cosine to FINAL_LR of itself over ``iters`` iterations; once the loss stops
      falling beyond its noise (plateau), the fit goes straight to its tail, where the
      rate falls to FINAL_LR. The result is the mean of the tail's iterates (Polyak
      averaging), the last AVERAGE_TAIL of the iterations at most;
    - the polish (``polish``): a Gauss-Newton step from that mean (polish_step).

    ``options``: FitOptions (its defaults where None).
    """
    import drjit as dr
    options = options or FitOptions()
    check_ad_variant()
    options.check()
    iters, spp, lr, seed = options.iters, options.spp, options.lr, options.seed
    stop, report = options.stop, options.report
    scenes = as_list(scene)
    targets = [np.asarray(t, np.float64) for t in as_list(target)]
    if len(scenes) != len(targets):
        raise FitError(f'{len(scenes)} scenes but {len(targets)} targets')
    prob = Problem(scenes, targets, names)
    latents = prob.latents
    base_lr = {lat.key: lr * LR_SCALE[lat.kind] for lat in latents}
    tail_len = max(iters - max(int(iters * (1 - AVERAGE_TAIL)), 0), 1)

    prob.apply({lat.key: lat.init for lat in latents})
    before = (identifiability(prob, spp, seed, tail_len) if report == 'both' else None)
    start_img = prob.image(0, spp * 4, seed)
    t0 = time.perf_counter()
    stage: Optional[GlobalStage] = None
    start = {lat.key: np.array(lat.init) for lat in latents}
    interrupted = False
    if options.global_search:
        staged, interrupted = guarded(stop, global_stage, prob, lr, seed + 10 ** 5)
        if staged is not None:
            start, stage = staged
    bar = Progress(iters, 'fit') if options.progress else None
    losses: list[float] = []
    rounds, done = 0, 0
    polished: Optional[Polished] = None
    budget, extended = iters, 0   # iterations allowed now; iterations added past iters
    while True:
        run = local_stage(prob, start, budget - done, base_lr, spp, seed + 1 + done, stop,
                          bar, top=1.0 if rounds == 0 else ROUND_LR,
                          plateau_stop=options.plateau_stop)
        losses += run['losses']
        done += len(run['losses'])
        interrupted = interrupted or run['interrupted']
        tail, grads = run['tail'], run['grads']
        if interrupted or not tail:
            tail, grads = [run['recent']], []  # the parameters of the last finished iteration
        # the mean as first + mean offset: values that did not move stay exactly as they were
        mean = {lat.key: type(lat.init)(tail[0][lat.key] + np.mean(
            [t[lat.key] - tail[0][lat.key] for t in tail], axis=0)) for lat in latents}
        if interrupted or not options.polish or not losses:
            break
        stepped, interrupted = guarded(stop, polish_step, prob, mean, tail, grads, spp,
                                       seed + 2 * 10 ** 5 + 7 * rounds)
        if stepped is not None:
            mean, polished = stepped
        rounds += 1
        # the step went further than its noise: the fit was still on its way; go on
        # from where it stepped to, while iterations are left, and past --iters up to a
        # ceiling that grows with how far the step went (EXTEND_*)
        if (interrupted or polished is None or not polished.kept
                or polished.moved <= POLISH_CONVERGED):
            break
        if budget - done < 2 * PLATEAU_WINDOW or rounds >= MAX_ROUNDS:
            more = extension(iters, extended, polished.moved)
            if not more:
                break
            extended += more
            budget = done + more
            if bar:
                bar.total += more
                bar.label = 'fit (still moving: going on)'
        start = {k: np.array(v) for k, v in mean.items()}
    if bar and done < budget and not interrupted:
        bar.step(budget - done)
    seconds = time.perf_counter() - t0
    if not losses:
        raise FitError('the fit was interrupted before its first iteration; nothing to write')
    plateau_at = run['plateau_at']
    window = run['window']
    tail_from = run['tail_from']
    if polished is not None:
        seconds -= polished.curvature_seconds
    prob.timings['loop'] = time.perf_counter() - t0 - (stage.seconds if stage else 0)
    if stage is not None and stage.rivals and not interrupted:
        t2 = time.perf_counter()
        confirm_rivals(prob, stage, mean, spp * 2, seed + 3 * 10 ** 5)
        prob.timings['rivals'] = time.perf_counter() - t2
    prob.apply(mean)
    values = {lat.key: np.array(lat.to_param(mean[lat.key])) for lat in latents}
    t1 = time.perf_counter()
    after = (identifiability(prob, spp, seed + 2, len(tail), tail=tail, grads=grads,
                             stage=stage, polished=polished)
             if report and not interrupted else None)
    report_seconds = time.perf_counter() - t1 + (polished.curvature_seconds if polished else 0)
    fit_img = prob.image(0, spp * 4, seed + 10 ** 6)
    # still falling: the last two windows of the main phase differ beyond their noise
    converged = (polished.moved <= POLISH_CONVERGED if polished is not None and polished.kept
                 else plateau_at is not None or (
                     len(losses) >= 2 * window and plateau(losses[:tail_from] or losses, window)))
    result = FitResult(values, losses, seconds, start_img, fit_img, targets[0], None,
                       [(lat.name, lat.key) for lat in latents], interrupted=interrupted,
                       before=before, after=after, stage=stage, polished=polished,
                       report_seconds=report_seconds, converged=bool(converged),
                       plateau_at=plateau_at, rounds=rounds,
                       extended=max(done - iters, 0),  # iterations past iters (EXTEND_*)
                       timings=dict(prob.timings))
    dr.eval()
    return result
