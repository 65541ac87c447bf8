"""Fit fakefur parameters to a picture by differentiable rendering.

``fit(scene, target, params)`` renders an XML scene in an AD variant, compares
it with a target image (relative L2 in linear space; a PNG target is decoded
from sRGB) and optimises the named fakefur parameters with Mitsuba's Adam. Each
parameter keeps to its valid range: colours and the [0, 1] parameters are
clamped after every step; the unbounded positive ones (density, hair_area,
exponent, length, radii) are optimised as logarithms, so that their steps are
relative. Constant and bitmap-textured parameters both work (a bitmap's texels
are the unknowns). The result can be written as the fitted XML scene.
"""

import os
import re
import time
import xml.etree.ElementTree as ET

import numpy as np

from . import xmlscene
from .bsdfs.fakefur import is_coat
from .images import ImageError, read_linear, tonemap, write_exr
from .params import COLOR_PARAMS, FLOAT_PARAMS, LAYER_HEIGHT_PARAMS, shape_name
from .scene import Progress, SceneError, load_scene

FITTABLE = tuple(COLOR_PARAMS) + tuple(FLOAT_PARAMS)
# seconds of the last fit's parts (loop, stage_steps, jacobians, ...), for the benchmark
TIMINGS = {}
NOT_DIFFERENTIABLE = ('hair_count', 'tangent_space')
REL_EPS = 1e-2


class FitError(ValueError):
    """Bad input to a fit: one line naming the problem."""


def load_target(path):
    """A target image as linear RGB float (H, W, 3): EXR as is, PNG decoded from sRGB."""
    try:
        return read_linear(path)
    except ImageError as e:
        raise FitError(f'target {e}') from None


def fakefur_prefixes(params):
    """Traversal prefixes of the scene's fakefur BSDFs (they alone expose hair_count)."""
    # in the scene's order, not sorted: an unnamed shape's key holds an address, which
    # differs between loads of the same scene (the views of a fit)
    return [k[:-len('.hair_count')] for k in params.keys() if k.endswith('.hair_count')]


def resolve(params, names):
    """[(name, scene parameter key)] for the requested fakefur parameter names."""
    prefixes = fakefur_prefixes(params)
    if not prefixes:
        raise FitError('the scene has no fakefur BSDF to fit')
    out = []
    for name in names:
        if name in NOT_DIFFERENTIABLE:
            raise FitError(f'"{name}" is not differentiable; fit one of ' + ', '.join(FITTABLE))
        if name not in FITTABLE:
            raise FitError(f'unknown fakefur parameter "{name}"; fit one of '
                           + ', '.join(FITTABLE))
        found = False
        for prefix in prefixes:
            for leaf in ('value', 'data'):
                key = f'{prefix}.{name}.{leaf}'
                if key in params.keys():
                    out.append((name, key))
                    found = True
        if not found:
            raise FitError(f'"{name}" is not a texture of the scene\'s fakefur BSDF '
                           '(is it given as length / radii, or a texture without values?)')
    return out


class Latent:
    """The unconstrained variable behind one scene parameter, and its map back.

    params.py says how each moves: 'log' (positive, optimised as its logarithm, so
    that steps are relative), 'unit' (clamped to [0, 1]; the colours too), 'free'
    (clamped to its range where it has one).
    """

    def __init__(self, name, key, value):
        import drjit as dr
        self.name, self.key = name, key
        if name in COLOR_PARAMS:
            self.kind, self.lo, self.hi = 'unit', 0.0, 1.0
        else:
            p = FLOAT_PARAMS[name]
            self.kind = p.fit
            self.lo, self.hi = (0.0, 1.0) if p.fit == 'unit' else (p.lo, p.hi)
        v = type(value)(value)
        if self.kind == 'log':
            v = dr.log(dr.maximum(v, 1e-6))
        self.init = v

    def to_param(self, u):
        import drjit as dr
        if self.kind == 'log':
            return dr.exp(u)
        return u

    def project(self, u):
        import drjit as dr
        if self.kind == 'log':
            return dr.clip(u, -14.0, 14.0)
        if self.lo is not None:
            u = dr.maximum(u, self.lo)
        if self.hi is not None:
            u = dr.minimum(u, self.hi)
        return u


def loss_fn(img, target):
    """Relative L2 in linear space: mean (img - target)^2 / (target^2 + REL_EPS)."""
    import drjit as dr
    return dr.mean(dr.square(img - target) / (dr.square(target) + REL_EPS), axis=None)


def check_ad_variant():
    import mitsuba as mi
    v = mi.variant()
    if v is None or '_ad_' not in v:
        raise FitError(f'fitting needs an AD variant (llvm_ad_rgb, cuda_ad_rgb); the '
                       f'active one is {v}')
    if not (v.endswith('_rgb')):
        raise FitError(f'fitting compares RGB images; use an _ad_rgb variant, not {v}')


class FitResult:
    """What a fit found.

    ``values``: scene key -> fitted value (numpy); ``keys``: [(name, key)];
    ``losses``: the loss per iteration; ``interrupted``: stopped early (Ctrl-C), the
    values being the best so far; ``before`` / ``after``: the identifiability report
    (:func:`identifiability`) at the start and at the fitted values, where asked for.
    ``start_img`` / ``fit_img`` / ``target``: the first view's images.
    """

    def __init__(self, values, losses, seconds, start_img, fit_img, target, scene_path, keys):
        self.values, self.losses, self.seconds = values, losses, seconds
        self.start_img, self.fit_img, self.target = start_img, fit_img, target
        self.scene_path, self.keys = scene_path, keys
        self.interrupted = False
        self.iterations = len(losses)
        self.before = self.after = None


def _as_list(x):
    return list(x) if isinstance(x, (list, tuple)) else [x]


def fit(scene_path, target, names, iters=100, spp=8, lr=0.05, defines=None, seed=0,
        progress=True, views=None, stop=None, report=False, global_search=True, polish=True):
    """Fit fakefur parameters ``names`` of the XML scene to ``target``.

    ``target`` is a path or an array, or a list of them: one per view. ``views`` is a
    list of defines (name -> value) per view, on top of ``defines`` (e.g. another
    sensor or light direction that the scene declares with ``<default>``); all views
    share the fitted parameters. The active variant must be an AD RGB one. Returns a
    FitResult whose ``values`` maps each scene key to its fitted value (numpy).
    """
    check_ad_variant()
    if not scene_path.endswith('.xml'):
        raise FitError(f'scene "{scene_path}" must be an XML scene (the fit is written '
                       'back as XML)')
    targets = [load_target(t) if isinstance(t, str) else np.asarray(t, np.float64)
               for t in _as_list(target)]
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
    result = fit_scene(scenes, targets, names, iters, spp, lr, seed, progress, stop=stop,
                       report=report, global_search=global_search, polish=polish)
    result.scene_path = scene_path
    return result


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
COARSE_FACTOR = 4
COARSE_MIN = 16
GLOBAL_DISTINCT = 1.5
GLOBAL_SIGMAS = 2.0
GLOBAL_CHECKS = 4       # the ends' losses: renders each, common random numbers
GLOBAL_CHECK_SPP = 16


def check_layer_heights(scenes, names):
    """Refuse to fit a parameter that sets the height of a fur layer the scenes grew: the
    shell is built once, when the scene loads, and would not follow."""
    for scene in scenes:
        for shape in scene.shapes():
            coat = shape.bsdf()
            if not (is_coat(coat) and coat.layer_grown):
                continue
            for name in names:
                if name in LAYER_HEIGHT_PARAMS and coat.has_texture(name):
                    raise FitError(f'"{name}" sets the height of the fur layer ("shell") of '
                                   f'{shape_name(shape)}, which is grown once, when the scene '
                                   f'loads, and would not follow the fit: fit "{name}" '
                                   'without "shell", then give the coat "shell" again')


class _Problem:
    """The views (scene, parameters, target) and the latents that they share."""

    def __init__(self, scenes, targets, names):
        import mitsuba as mi
        self.views = []
        for scene, target in zip(scenes, targets):
            w, h = mi.traverse(scene.sensors()[0])['film.size']
            if target.shape[:2] != (h, w):
                raise FitError(f'target is {target.shape[1]}x{target.shape[0]} but the '
                               f'scene renders {w}x{h}')
            self.views.append((scene, mi.traverse(scene),
                               mi.TensorXf(target.astype(np.float32))))
        first = self.views[0][1]
        self.resolved = resolve(first, names)
        # each view's own keys, by position (an unnamed shape's key differs per load)
        self.keys = []
        for _, params, _ in self.views:
            mine = resolve(params, names)
            if [n for n, _ in mine] != [n for n, _ in self.resolved]:
                raise FitError('the views differ in their fakefur BSDFs: give every view '
                               'the same scene, changed only by its <default>s')
            self.keys.append({k0: k for (_, k0), (_, k) in zip(self.resolved, mine)})
        check_layer_heights(scenes, names)
        self.latents = [Latent(n, k, first[k]) for n, k in self.resolved]
        self.films = [mi.traverse(scene.sensors()[0]) for scene in scenes]
        self.full = [(list(f['film.size']), list(f['film.crop_size']),
                      list(f['film.crop_offset'])) for f in self.films]
        self.targets = [t for _, _, t in self.views]
        self.frozen, self.traced = {}, False   # frozen steps by (kind, spp, film size)

    def coarse_factor(self):
        """The largest factor <= COARSE_FACTOR that divides every view's film and leaves
        it at least COARSE_MIN pixels across, or 1 (a film with a crop window stays whole)."""
        for f in range(COARSE_FACTOR, 1, -1):
            if all(size == crop and offset == [0, 0] and size[0] % f == 0 and size[1] % f == 0
                   and min(size) // f >= COARSE_MIN for size, crop, offset in self.full):
                return f
        return 1

    def set_resolution(self, f):
        """Render every view at 1 / f of its film's width and height, against its target
        averaged over f x f pixels (f = 1: as loaded)."""
        import mitsuba as mi
        views = []
        for (scene, params, _), film, target, (size, _, _) in zip(self.views, self.films,
                                                                   self.targets, self.full):
            w, h = size[0] // f, size[1] // f
            film['film.size'] = [w, h]
            film['film.crop_size'] = [w, h]
            film.update()
            t = np.array(target, np.float64)
            t = t.reshape(h, f, w, f, t.shape[2]).mean(axis=(1, 3)) if f > 1 else t
            views.append((scene, params, mi.TensorXf(t.astype(np.float32)) if f > 1
                          else target))
        self.views = views

    def apply(self, values):
        """Set every view's parameters from latent values (key -> Dr.Jit array)."""
        import drjit as dr
        for (_, params, _), keys in zip(self.views, self.keys):
            for lat in self.latents:
                p = lat.to_param(self._latent(lat, values))
                if not dr.grad_enabled(p):
                    dr.make_opaque(p)   # as _leaves: no constant compiled in
                params[keys[lat.key]] = p
            params.update()

    def decorrelated(self, spp, seed):
        """(loss, surrogate): the mean loss over the views from one render, and a value
        whose gradient is the loss's from another, independent one: d/dtheta of
        mean(w (a - t) b) * 2 with a held fixed. The samples split between the two
        renders. One render for both would correlate the image with its derivative, and
        the gradient would then also descend the render's own variance (a bias towards
        coats that render with less noise: a dimmer highlight and a paler hair)."""
        import drjit as dr
        import mitsuba as mi
        sa, sb = max(spp // 2, 1), max(spp - spp // 2, 1)
        total, surrogate = 0.0, 0.0
        for i, (scene, params, target) in enumerate(self.views):
            with dr.suspend_grad():
                a = mi.render(scene, params, seed=seed + 7919 * i, spp=sa)
            b = mi.render(scene, params, seed=seed + 7919 * i + 3571, spp=sb)
            weight = dr.detach(2 * (a - target) / (dr.square(target) + REL_EPS))
            total = total + loss_fn(a, target)
            surrogate = surrogate + dr.mean(weight * b, axis=None)
        n = len(self.views)
        return total / n, surrogate / n

    # -- frozen steps: the renders and their backward pass replayed, not traced ------

    def _frozen(self, kind, spp, body):
        """The frozen function (``dr.freeze``) of ``body(scenes, targets, seed)`` for this
        kind, spp and film size (the film's size is not an input Dr.Jit sees); None in a
        variant that Dr.Jit cannot freeze, or once it refused (then traced)."""
        import drjit as dr
        import mitsuba as mi
        if self.traced or not dr.is_jit_v(mi.Float):
            return None
        size = tuple(tuple(f['film.size']) for f in self.films)
        key = (kind, spp, size)
        if key not in self.frozen:
            self.frozen[key] = dr.freeze(body)
        return self.frozen[key]

    def _run(self, kind, spp, body, seed, leaves=None):
        """``body(scenes, targets, seed)`` through its frozen function where there is one;
        where Dr.Jit refuses to record it (a plugin that the scenes do not hold is alive
        in this process), it says so once and every later step is traced, as where a
        fitted parameter reaches the BSDF through a copy (_leaves)."""
        import drjit as dr
        import mitsuba as mi
        scenes = [scene for scene, _, _ in self.views]
        targets = [t for _, _, t in self.views]
        frozen = self._frozen(kind, spp, body)
        if frozen is None:
            return body(scenes, targets, seed, leaves)
        try:
            return frozen(scenes, targets, dr.opaque(mi.UInt32, seed), leaves)
        except RuntimeError as e:
            why = str(e.__cause__ or '')
            if 'validate()' in why:
                why = ('a plugin that the scene does not hold is alive in this process, and '
                       'Dr.Jit cannot freeze a render that reaches it')
            else:
                raise
            self.traced = True
            mi.Log(mi.LogLevel.Warn, f'fakefur fit: steps are traced, not frozen (slower): {why}')
            return body(scenes, targets, seed, leaves)

    @staticmethod
    def _latent(lat, values):
        """values[lat.key] as the latent's Dr.Jit type (numpy arrays converted)."""
        import drjit as dr
        v = values[lat.key]
        return v if dr.is_array_v(v) else type(lat.init)(np.asarray(v, np.float32))

    def _leaves(self, values):
        """Set every view's parameters from latent values (key -> Dr.Jit array) as
        differentiable leaves of their own (no AD edge to the latents: the frozen
        functions take them as inputs). Returns per view {latent key: leaf} (a texture
        may hold a copy of its leaf, so derivatives are the leaves' own)."""
        import drjit as dr
        leaves = []
        for (_, params, _), keys in zip(self.views, self.keys):
            mine = {}
            for lat in self.latents:
                p = dr.detach(lat.to_param(dr.detach(self._latent(lat, values))))
                dr.make_opaque(p)   # an input, not a constant compiled into the kernels
                dr.enable_grad(p)
                params[keys[lat.key]] = p
                mine[lat.key] = p
            params.update()
            leaves.append(mine)
            if not self.traced and any(_indices(params[keys[k]]) != _indices(p)
                                       for k, p in mine.items()):
                # the scene holds a copy of the leaf (a bitmap's texture built from its
                # texels): inside a frozen function no AD edge would lead back to it
                self.traced = True
                import mitsuba as mi
                mi.Log(mi.LogLevel.Warn, 'fakefur fit: steps are traced, not frozen '
                       '(slower): a fitted parameter reaches the BSDF through a texture '
                       'built from it (a bitmap), whose derivatives Dr.Jit cannot follow '
                       'into a frozen step')
        return leaves

    def derivatives(self, values, tangent, spp, seed):
        """Per view, the render's derivative (forward-mode AD, numpy) at latent values
        along ``tangent`` (key -> Dr.Jit array: a direction in the latents), from one
        frozen replay; the tangent reaches the parameters by Latent.to_param's chain rule."""
        import drjit as dr
        import mitsuba as mi
        leaves = self._leaves(values)
        for mine in leaves:
            for lat in self.latents:
                d = tangent[lat.key]
                if lat.kind == 'log':
                    d = d * dr.exp(dr.detach(self._latent(lat, values)))
                d = type(lat.init)(d)
                dr.make_opaque(d)
                dr.set_grad(mine[lat.key], d)

        def body(scenes, targets, seed, leaves):
            imgs = [mi.render(scene, params, seed=seed + 97 * v, spp=spp)
                    for v, (scene, params, _) in enumerate(self.views)]
            dr.forward_to(*imgs)
            return [dr.grad(img) for img in imgs]

        return [np.array(g, np.float64)
                for g in self._run('derivatives', spp, body, seed, leaves)]

    def gradient(self, values, spp, seed):
        """(loss, {key: d loss / d latent}) at latent values (key -> Dr.Jit array): the
        loss and gradient of ``decorrelated`` from one frozen replay of its renders and
        their backward pass. Each view's parameters are set as leaves
        outside the frozen function; the gradient comes back to the latents by the chain
        rule of Latent.to_param."""
        import drjit as dr
        leaves = self._leaves(values)

        def body(scenes, targets, seed, leaves):
            loss, surrogate = self.decorrelated(spp, seed)
            dr.backward(surrogate)
            return loss, [{k: dr.grad(p) for k, p in mine.items()} for mine in leaves]

        loss, grads = self._run('gradient', spp, body, seed, leaves)
        out = {}
        for lat in self.latents:
            g = sum(per_view[lat.key] for per_view in grads)
            if lat.kind == 'log':  # d exp(u) / du = exp(u)
                g = g * dr.exp(dr.detach(self._latent(lat, values)))
            out[lat.key] = type(lat.init)(g)
        return loss, out

    def primal_loss(self, spp, seed):
        """The mean loss over the views from one render each, no AD (frozen)."""
        import drjit as dr
        import mitsuba as mi

        def body(scenes, targets, seed, leaves):
            total = 0.0
            with dr.suspend_grad():
                for v, (scene, params, target) in enumerate(self.views):
                    img = mi.render(scene, params, seed=seed + 7919 * v, spp=spp)
                    total = total + loss_fn(img, target)
            return total / len(self.views)

        return float(np.array(self._run('primal', spp, body, seed)).ravel()[0])

    def image(self, view, spp, seed):
        import mitsuba as mi
        scene, params, _ = self.views[view]
        return np.array(mi.render(scene, params, seed=seed, spp=spp))[..., :3]


def _indices(x):
    """The JIT and AD variable indices that hold a Dr.Jit value (one pair per lane
    array): two values with equal indices are the same variables."""
    import drjit as dr
    if dr.is_tensor_v(x):
        return _indices(x.array)
    if dr.depth_v(x) > 1:
        return [i for c in x for i in _indices(c)]
    return [x.index, x.index_ad]


def _adam(prob, lr, start):
    """Mitsuba's Adam over the problem's latents, started at ``start`` (key -> value)."""
    import mitsuba as mi
    opt = mi.ad.Adam(lr=lr)
    for lat in prob.latents:
        opt[lat.key] = type(lat.init)(start[lat.key])
    return opt


def _step(prob, opt, latents, spp, seed):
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


def _plateau(losses, window):
    """Whether the loss has stopped falling beyond its noise: the mean of the last
    ``window`` losses is not below that of the ``window`` before by PLATEAU_SIGMAS
    standard errors of their difference."""
    if len(losses) < 2 * window:
        return False
    a, b = np.asarray(losses[-2 * window:-window]), np.asarray(losses[-window:])
    se = np.sqrt(a.var(ddof=1) / window + b.var(ddof=1) / window)
    return a.mean() - b.mean() < PLATEAU_SIGMAS * se


def _log_grid(prob):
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

    def __init__(self, names, starts, best, rivals, seconds, factor):
        self.names, self.starts, self.best = names, starts, best
        self.rivals, self.seconds, self.factor = rivals, seconds, factor

    def rival_values(self, name, key):
        """The values (not latents) of parameter ``name`` (scene key ``key``) at its rivals."""
        return sorted(float(np.exp(np.asarray(self.starts[g]['values'][key]).ravel()[0]))
                      for g in self.rivals.get(name, []))


def confirm_rivals(prob, stage, fitted, spp, seed):
    """Keep the rivals whose ends, at full resolution, fit the target within
    GLOBAL_SIGMAS standard errors of the fitted latents (common random numbers)."""
    at = {k: np.array(v, np.float64) for k, v in fitted.items()}
    kept = {}
    for name, starts in stage.rivals.items():
        for g in starts:
            gap, se = _paired_loss_gap(prob, at, stage.starts[g]['values'], spp, seed)
            if gap <= GLOBAL_SIGMAS * se:
                kept.setdefault(name, []).append(g)
    stage.rivals = kept
    prob.apply(fitted)


def global_stage(prob, lr, seed):
    """Multi-start on a log scale, at low resolution and spp: from every point of
    _log_grid, GLOBAL_ITERS Adam steps of all the parameters (the others from their
    start values); returns the latents of the start that ended lowest, and a
    GlobalStage saying what each start found."""
    t0 = time.perf_counter()
    logs, grid = _log_grid(prob)
    latents = prob.latents
    base = {lat.key: np.array(lat.init) for lat in latents}
    if not grid:
        return base, None
    f = prob.coarse_factor()
    spp = GLOBAL_SPP if f > 1 else 1
    prob.set_resolution(f)
    starts = []
    try:
        for g, offsets in enumerate(grid):
            start = dict(base)
            for lat, off in zip(logs, offsets):
                start[lat.key] = np.array(lat.init) + off
            opt = _adam(prob, lr, start)
            for lat in latents:
                opt.set_learning_rate({lat.key: lr * LR_SCALE[lat.kind] * GLOBAL_LR})
            losses = [_step(prob, opt, latents, spp, seed + 7 + 131 * g + it)[0]
                      for it in range(GLOBAL_ITERS)]
            starts.append(dict(values={lat.key: np.array(opt[lat.key]) for lat in latents},
                               start=[float(np.asarray(start[lat.key]).ravel()[0])
                                      for lat in logs], steps=losses))
        # the ends compared with common random numbers: the short fits' own losses are
        # too noisy to tell the starts apart
        TIMINGS['stage_steps'] = time.perf_counter() - t0
        losses = np.array([[_primal_loss(prob, s['values'], GLOBAL_CHECK_SPP,
                                         seed + 3 + 57 * r) for r in range(GLOBAL_CHECKS)]
                           for s in starts])
    finally:
        prob.set_resolution(1)
    best = int(np.argmin(losses.mean(axis=1)))
    b = starts[best]
    rivals = {}
    for g, other in enumerate(starts):
        other['loss'] = float(losses[g].mean())
        gap = losses[g] - losses[best]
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


def _guarded(stop, fn, *args):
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


def _local_stage(prob, start, iters, base_lr, spp, seed, stop, bar, top=1.0):
    """Adam from ``start`` for at most ``iters`` iterations: the learning rate (``top``
    times ``base_lr``) falls along a cosine to FINAL_LR over ``iters``; once the loss
    stops falling beyond its noise (_plateau) the run goes straight to its tail, where
    the rate falls to FINAL_LR, the last AVERAGE_TAIL of the iterations at most.
    Returns its losses, the tail's iterates and gradients, the last iterate, where the
    plateau was found, and whether it was interrupted."""
    latents = prob.latents
    opt = _adam(prob, 1.0, start)
    losses, tail, grads = [], [], []
    tail_from, end = max(int(iters * (1 - AVERAGE_TAIL)), 0), iters
    window = max(PLATEAU_WINDOW, iters // 12)
    plateau_at, interrupted = None, False
    recent = {k: np.array(v) for k, v in start.items()}

    def cosine(i, hi):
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
        got, interrupted = _guarded(stop, _step, prob, opt, latents, spp, seed + it)
        if interrupted:
            break
        value, grad = got
        snapshot = {lat.key: np.array(opt[lat.key]) for lat in latents}
        losses.append(value)
        recent = snapshot
        if it >= tail_from:
            tail.append(snapshot)
            grads.append(grad)
        elif (it + 1) % window == 0 and _plateau(losses, window):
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


def fit_scene(scene, target, names, iters=100, spp=8, lr=0.05, seed=0, progress=True,
              stop=None, report=False, global_search=True, polish=True):
    """Fit fakefur parameters ``names`` of loaded scene(s) to linear RGB image(s).

    ``scene`` and ``target`` may be lists (one per view). Two stages:

    - global (``global_search``, where a scalar log parameter such as the exponent or
      the density is fitted): short fits from a grid of its values on a log scale, at
      low resolution and spp (global_stage); the best start goes on;
    - local: Adam, with a learning rate per kind of parameter (LR_SCALE) falling along
      a cosine to FINAL_LR of itself over ``iters`` iterations; once the loss stops
      falling beyond its noise (_plateau), the fit goes straight to its tail, where the
      rate falls to FINAL_LR. The result is the mean of the tail's iterates (Polyak
      averaging), the last AVERAGE_TAIL of the iterations at most;
    - the polish (``polish``): a Gauss-Newton step from that mean (polish_step).

    ``stop()``, if given, is asked after an exception (e.g. the render cancelled by
    Ctrl-C): if it says so, the fit ends early with the best parameters so far
    (``result.interrupted``). ``report``: measure what the target constrains at the
    fitted values (``result.after``; 'both' also before, at the start values).
    """
    import drjit as dr
    check_ad_variant()
    if iters < 1 or spp < 1:
        raise FitError(f'iters and spp must be >= 1, got {iters} and {spp}')
    scenes = _as_list(scene)
    targets = [np.asarray(t, np.float64) for t in _as_list(target)]
    if len(scenes) != len(targets):
        raise FitError(f'{len(scenes)} scenes but {len(targets)} targets')
    prob = _Problem(scenes, targets, names)
    latents = prob.latents
    base_lr = {lat.key: lr * LR_SCALE[lat.kind] for lat in latents}
    tail_len = max(iters - max(int(iters * (1 - AVERAGE_TAIL)), 0), 1)

    prob.apply({lat.key: lat.init for lat in latents})
    before = (identifiability(prob, spp, seed, tail_len) if report == 'both' else None)
    start_img = prob.image(0, spp * 4, seed)
    t0 = time.perf_counter()
    stage = None
    start = {lat.key: np.array(lat.init) for lat in latents}
    interrupted = False
    if global_search:
        got, interrupted = _guarded(stop, global_stage, prob, lr, seed + 10 ** 5)
        if not interrupted:
            start, stage = got
    bar = Progress(iters, 'fit') if progress else None
    losses, rounds, polished, done = [], 0, None, 0
    budget, extended = iters, 0   # iterations allowed now; iterations added past iters
    while True:
        run = _local_stage(prob, start, budget - done, base_lr, spp, seed + 1 + done, stop,
                           bar, top=1.0 if rounds == 0 else ROUND_LR)
        losses += run['losses']
        done += len(run['losses'])
        interrupted = interrupted or run['interrupted']
        tail, grads = run['tail'], run['grads']
        if interrupted or not tail:
            tail, grads = [run['recent']], []  # the parameters of the last finished iteration
        # the mean as first + mean offset: values that did not move stay exactly as they were
        mean = {lat.key: type(lat.init)(tail[0][lat.key] + np.mean(
            [t[lat.key] - tail[0][lat.key] for t in tail], axis=0)) for lat in latents}
        if interrupted or not polish or not losses:
            break
        got, interrupted = _guarded(stop, polish_step, prob, mean, tail, grads, spp,
                                    seed + 2 * 10 ** 5 + 7 * rounds)
        if not interrupted:
            mean, polished = got
        rounds += 1
        # the step went further than its noise: the fit was still on its way; go on
        # from where it stepped to, while iterations are left, and past --iters up to a
        # ceiling that grows with how far the step went (EXTEND_*)
        if interrupted or not polished.kept or polished.moved <= POLISH_CONVERGED:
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
    TIMINGS['loop'] = time.perf_counter() - t0 - (stage.seconds if stage else 0)
    if stage is not None and stage.rivals and not interrupted:
        t2 = time.perf_counter()
        confirm_rivals(prob, stage, mean, spp * 2, seed + 3 * 10 ** 5)
        TIMINGS['rivals'] = time.perf_counter() - t2
    prob.apply(mean)
    values = {lat.key: np.array(lat.to_param(mean[lat.key])) for lat in latents}
    t1 = time.perf_counter()
    after = (identifiability(prob, spp, seed + 2, len(tail), tail=tail, grads=grads,
                             stage=stage, polished=polished)
             if report and not interrupted else None)
    report_seconds = time.perf_counter() - t1 + (polished.curvature_seconds if polished else 0)
    fit_img = prob.image(0, spp * 4, seed + 10 ** 6)
    result = FitResult(values, losses, seconds, start_img, fit_img, targets[0], None,
                       [(lat.name, lat.key) for lat in latents])
    result.interrupted = interrupted
    result.before, result.after = before, after
    result.stage, result.report_seconds = stage, report_seconds
    result.polished = polished
    # still falling: the last two windows of the main phase differ beyond their noise
    result.converged = (polished.moved <= POLISH_CONVERGED if polished is not None and
                        polished.kept else plateau_at is not None or (
                            len(losses) >= 2 * window and _plateau(losses[:tail_from] or losses,
                                                                   window)))
    result.plateau_at, result.rounds = plateau_at, rounds
    result.extended = max(done - iters, 0)  # iterations past --iters (EXTEND_*)
    dr.eval()
    return result


# -- the polish: Gauss-Newton steps from the averaged tail ------------------------------

# In a flat valley (a colour trading off against ks and the exponent) Adam creeps, and
# its noisy loss stops falling long before it arrives. The polish takes the Gauss-Newton
# step theta - H^-1 g from the tail's mean: g is the tail's mean gradient, each moved to
# the mean by H as the quadratic model says (POLISH_RENDERS fresh ones where there is no
# tail). Steps are clipped to TRUST (latent units) per component, and the step is kept
# only where its loss is not worse than the mean's by POLISH_SIGMAS standard errors
# (common random numbers, POLISH_CHECKS paired renders at 2x the spp: 3 gave the
# standard error 2 degrees of freedom, and on the scan a good step was thrown away;
# each is a frozen replay now).
POLISH_RENDERS = 8
POLISH_CHECKS = 12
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


def extension(iters, extended, moved):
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

    def __init__(self, dirs, jac_a, jac_b, hess, grads, kept, seconds, curvature_seconds):
        self.dirs, self.jac_a, self.jac_b, self.hess = dirs, jac_a, jac_b, hess
        self.grads, self.kept = grads, kept
        self.seconds, self.curvature_seconds = seconds, curvature_seconds


def _to_dr(lat, x):
    """A latent's value (numpy) as its Dr.Jit type."""
    return type(lat.init)(np.asarray(x, np.float32))


def _as_dirs(values, dirs, latents):
    """A {key: latent array} as its components along ``dirs``."""
    return np.array([_along(values[latents[i].key], c) for _, i, c in dirs])


def _gradient_samples(prob, at, dirs, spp, seed, n):
    """``n`` decorrelated gradients of the loss at latents ``at`` along ``dirs``."""
    latents = prob.latents
    values = {lat.key: _to_dr(lat, at[lat.key]) for lat in latents}
    out = []
    for r in range(n):
        _, g = prob.gradient(values, spp, seed + 1009 * (r + 1))
        out.append([_along(g[latents[i].key], c) for _, i, c in dirs])
    return np.array(out)


def _newton_step(prob, at, dirs, hess, g):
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
        out[lat.key] = np.array(lat.project(_to_dr(lat, out[lat.key])))
    return out


def _primal_loss(prob, at, spp, seed):
    """The loss at latents ``at`` (key -> numpy) from one render per view, no AD."""
    prob.apply({lat.key: _to_dr(lat, at[lat.key]) for lat in prob.latents})
    return prob.primal_loss(spp, seed)


def _paired_loss_gap(prob, a, b, spp, seed):
    """(mean, standard error) of loss(b) - loss(a), rendered with common random numbers."""
    gaps = np.array([_primal_loss(prob, b, spp, seed + 17 * r)
                     - _primal_loss(prob, a, spp, seed + 17 * r) for r in range(POLISH_CHECKS)])
    return gaps.mean(), gaps.std(ddof=1) / np.sqrt(len(gaps))


def polish_step(prob, mean, tail, grads, spp, seed):
    """A Gauss-Newton step from the tail's mean (see TRUST and POLISH_*). Returns the
    latents (key -> Dr.Jit array) and a Polished."""
    t0 = time.perf_counter()
    latents = prob.latents
    dirs = _directions(latents)
    at = {k: np.array(v, np.float64) for k, v in mean.items()}
    jac_a = _jacobians(prob, mean, dirs, spp, seed)
    TIMINGS['jacobian_a'] = time.perf_counter() - t0
    jac_b = _jacobians(prob, mean, dirs, spp, seed + 5003)
    hess = _gauss_newton(jac_a, jac_b)
    t_curv = time.perf_counter() - t0
    TIMINGS['jacobians'] = t_curv
    x0 = _as_dirs(at, dirs, latents)
    if len(grads) > 2:  # the tail's gradients, each moved to the mean by the quadratic model
        samples = np.array([_as_dirs(g, dirs, latents) - hess @ (_as_dirs(t, dirs, latents) - x0)
                            for g, t in zip(grads, tail)])
    else:
        samples = _gradient_samples(prob, at, dirs, spp, seed + 77, POLISH_RENDERS)
    step = _newton_step(prob, at, dirs, hess, samples.mean(axis=0))
    t1 = time.perf_counter()
    gap, se = _paired_loss_gap(prob, at, step, spp * 2, seed + 991)
    TIMINGS['polish_check'] = time.perf_counter() - t1
    kept = bool(gap <= POLISH_SIGMAS * se)
    result = step if kept else at
    out = {lat.key: _to_dr(lat, result[lat.key]) for lat in latents}
    prob.apply(out)
    pol = Polished(dirs, jac_a, jac_b, hess, samples, kept, time.perf_counter() - t0, t_curv)
    # how far the step went, in standard deviations of its own noise, per direction
    hinv = np.linalg.pinv(hess, rcond=1e-6)
    sd = np.sqrt(np.maximum(np.diag(hinv @ np.atleast_2d(np.cov(samples.T)) @ hinv), 0)
                 / max(len(samples), 1))
    moved = np.abs(_as_dirs(step, dirs, latents) - x0) / np.maximum(sd, 1e-30)
    pol.moved_by = {label: float(m) for (label, _, c), m in zip(dirs, moved) if c is not None}
    pol.moved = max(pol.moved_by.values(), default=0.0)
    pol.points = dict(mean=x0, step=_as_dirs(step, dirs, latents), gap=(gap, se))
    return out, pol


# -- what the image constrains -----------------------------------------------------

# A parameter whose 3-sigma uncertainty after the fit would exceed WEAK (relative for a
# log parameter, absolute otherwise) is weakly constrained; beyond UNDETERMINED the
# local curvature cannot say, and the report gives no number. Parameters trade off
# along a direction where the normalised Gauss-Newton curvature falls below
# 1 - TRADE_OFF (for two, a correlation of their curvatures beyond TRADE_OFF).
WEAK = {'log': 0.10, 'unit': 0.03, 'free': 0.05}
UNDETERMINED = {'log': np.log(2.0), 'unit': 0.5, 'free': 1.0}
TRADE_OFF = 0.95
GRADIENT_RENDERS = 8
MAX_COMPONENTS = 3  # a parameter with more values (a bitmap) is probed as a whole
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

    def __init__(self, sigma, trade_offs, weak, kinds, averaged, parts=None,
                 undetermined=None, moving=None):
        self.sigma, self.trade_offs, self.weak = sigma, trade_offs, weak
        self.kinds, self.averaged = kinds, averaged
        self.parts = parts or {}
        self.undetermined = undetermined or {}
        self.moving = moving or {}

    def _fmt(self, label, x):
        if self.kinds[label] == 'log':
            return f'{100 * x:.3g} %'
        return f'{x:.3g}'

    def interval(self, label, value):
        """The 3-sigma interval (lo, hi) of a fitted ``value`` (a parameter's value, not
        its latent), or None where the target does not determine it."""
        if label in self.undetermined:
            return None
        d = (3 + self.moving.get(label, 0.0)) * self.sigma[label]
        if self.kinds[label] == 'log':
            return value * np.exp(-d), value * np.exp(d)
        return value - d, value + d

    def lines(self):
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

    def warnings(self):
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


def _directions(latents):
    """[(label, latent index, component or None for 'all values')]."""
    out = []
    for i, lat in enumerate(latents):
        n = np.asarray(lat.init).size
        if n == 1:
            out.append((lat.name, i, 0))
        elif n <= MAX_COMPONENTS:
            out += [(f'{lat.name}[{"rgb"[c] if n == 3 else c}]', i, c) for c in range(n)]
        else:
            out.append((f'{lat.name} (all {n} values)', i, None))
    return out


def _along(values, c):
    """A direction's component of a latent-sized array (c None: the sum of all)."""
    a = np.asarray(values, np.float64).ravel()
    return a.sum() if c is None else a[c]


def _current_latents(prob):
    """The latents' values now (back from the first view's scene parameters)."""
    import drjit as dr
    current = {}
    for lat in prob.latents:
        v = type(lat.init)(np.array(prob.views[0][1][lat.key]))
        current[lat.key] = dr.log(dr.maximum(v, 1e-6)) if lat.kind == 'log' else v
    return current


def _jacobians(prob, current, dirs, spp, seed):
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
            tangent[lat.key] = _to_dr(lat, d.reshape(shape))
        jac.append([g * w for g, w in zip(prob.derivatives(current, tangent, spp, seed),
                                          weights)])
    prob.apply(current)
    return jac


def _gauss_newton(jac_a, jac_b=None):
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


def _block_sums(x, block):
    """Sum an (H, W, ...) array over block x block tiles (edges cropped)."""
    h, w = (x.shape[0] // block) * block, (x.shape[1] // block) * block
    x = x[:h, :w]
    return x.reshape(h // block, block, w // block, block, *x.shape[2:]).sum(axis=(1, 3))


def _target_gradient_cov(prob, jac, spp, seed):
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


def _batch_means_cov(tail, dirs, latents):
    """The covariance of the tail's mean from BATCHES batch means of its iterates."""
    x = np.array([[_along(t[latents[i].key], c) for _, i, c in dirs] for t in tail])
    nb = min(BATCHES, len(x) // 2)
    if nb < 2:
        return None
    means = np.array([b.mean(axis=0) for b in np.array_split(x, nb)])
    return np.atleast_2d(np.cov(means.T)) / nb


def _clipped_albedo(prob, dirs):
    """{label: why} for the fitted parameters of a coat whose hair albedo
    (kd C_h + ks C_p) (rho_r + rho_t) / 2 reaches 1 - ALBEDO_MARGIN in a channel (the
    constants of the first view's fakefur BSDFs): the multiple-scattering chain clips it
    there (docs/MODEL.md), so the loss has a kink and the image barely responds to that
    channel's colour; no local curvature says where such a coat lies."""
    params = prob.views[0][1]
    out = {}

    def const(prefix, name, default):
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
        c, kd, ks, cp, rr, rt = got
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


def identifiability(prob, spp, seed, averaged=None, tail=None, grads=None, stage=None,
                    polished=None):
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
    current = _current_latents(prob)
    dirs = _directions(latents)
    k = len(dirs)
    if polished is not None:  # its curvature, and its gradients moved to the fit
        jac_a, jac_b, hess = polished.jac_a, polished.jac_b, polished.hess
    else:
        jac_a = _jacobians(prob, current, dirs, spp, seed)
        jac_b = _jacobians(prob, current, dirs, spp, seed + 5003)
        hess = _gauss_newton(jac_a, jac_b)
    if polished is not None:
        g = polished.grads
        averaged = len(g)
    elif grads and len(grads) > 2:
        g = np.array([[_along(gr[latents[i].key], c) for _, i, c in dirs] for gr in grads])
    else:  # the gradient's noise at the fit's spp, measured here
        g = _gradient_samples(prob, {k: np.array(v) for k, v in current.items()}, dirs, spp,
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
    TIMINGS['residuals'] = time.perf_counter() - t0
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
        for j in np.nonzero(np.abs(vecs) > 0.2)[0]:
            name = latents[dirs[j][1]].name
            if name not in members:
                members.append(name)
        if len(members) > 1:
            groups.append((tuple(members), float(lam)))
    kinds = {label: latents[i].kind for label, i, _ in dirs}
    weak = [label for label in sigma if 3 * sigma[label] > WEAK[kinds[label]]]
    undetermined = {}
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


# -- writing the fitted scene ---------------------------------------------------

def fitted_xml(result, out_path, defines=None):
    """Write the scene with the fitted values in place (bitmaps as EXRs beside it).

    The scene keeps its structure, comments and indentation. A fitted parameter whose
    element reads a ``<default>`` (``value="$density"``) keeps reading it, and the
    default takes the fitted value, so ``-D density=...`` still works on the fitted
    scene; one given literally is replaced in place. The ``defines`` the fit ran with
    update their defaults too.
    """
    tree = xmlscene.parse(result.scene_path)
    root = tree.getroot()
    base = os.path.dirname(os.path.abspath(result.scene_path))
    out_dir = os.path.dirname(os.path.abspath(out_path))
    defaults = {d.get('name'): d for d in root.iter('default')}
    for k, v in (defines or {}).items():
        if k in defaults:
            defaults[k].set('value', str(v))
    bsdfs = [b for b in root.iter('bsdf') if b.get('type') == 'fakefur']
    if len(bsdfs) != 1:
        raise FitError(f'the scene has {len(bsdfs)} fakefur BSDFs; writing the fit needs one')
    bsdf = bsdfs[0]
    for name, key in result.keys:
        value = result.values[key]
        node = next((c for c in bsdf if c.get('name') == name), None)
        if key.endswith('.data'):  # a bitmap's texels
            fname = os.path.join(out_dir, f'fitted_{name}.exr')
            arr = np.asarray(value, np.float32)
            arr = arr if arr.ndim == 3 else arr[..., None]
            write_exr(fname, np.repeat(arr, 3, axis=2) if arr.shape[2] == 1 else arr,
                      {'fitted': name})
            for s in node.iter('string'):
                if s.get('name') == 'filename':
                    s.set('value', fname)
            continue
        flat = np.asarray(value, np.float64).ravel()
        if node is not None and node.tag in ('texture',):
            raise FitError(f'"{name}" is a texture without stored values; cannot write it')
        text = (', '.join(f'{c:.6g}' for c in flat) if name in COLOR_PARAMS and flat.size == 3
                else f'{flat[0]:.6g}')
        ref = re.fullmatch(r'\$(\w+)', (node.get('value') or '').strip()) if node is not None \
            else None
        if ref and ref.group(1) in defaults:
            defaults[ref.group(1)].set('value', text)
            continue
        tag = 'rgb' if name in COLOR_PARAMS and flat.size == 3 else 'float'
        el = ET.Element(tag, name=name, value=text)
        if node is not None:
            xmlscene.replace(bsdf, node, el)
        else:  # a parameter the scene left at its default: add it, indented as the rest
            xmlscene.append(bsdf, el)
    # relative paths in the original stay valid from the new location
    xmlscene.rebase_paths(root, base, out_dir)
    with open(out_path, 'w', encoding='utf-8') as f:
        f.write(xmlscene.to_text(root, xmlscene.head_of(result.scene_path, root.tag)))


def pyplot():
    """matplotlib's pyplot (Agg), or FitError naming the extra that brings it."""
    try:
        import matplotlib
    except ImportError:
        raise FitError('fakefur fit draws its plot with matplotlib, which is not installed: '
                       'pip install "fakefur_mi[fit]"') from None
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_fit(result, out_png):
    """Loss against iteration, and target / start / fit side by side."""
    plt = pyplot()
    fig = plt.figure(figsize=(12, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    ax.semilogy(np.arange(1, len(result.losses) + 1), result.losses)
    ax.set_xlabel('iteration')
    ax.set_ylabel('relative L2 loss')
    ax.grid(alpha=0.3)
    for i, (img, title) in enumerate(((result.target, 'target'),
                                      (result.start_img, 'start'),
                                      (result.fit_img, 'fit'))):
        a = fig.add_subplot(1, 4, i + 2)
        a.imshow(tonemap(img))
        a.set_title(title)
        a.axis('off')
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
