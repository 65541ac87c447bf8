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
    return sorted(k[:-len('.hair_count')] for k in params.keys() if k.endswith('.hair_count'))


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
        progress=True, views=None, stop=None, report=False):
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
                       report=report)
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
        for _, params, _ in self.views[1:]:
            if resolve(params, names) != self.resolved:
                raise FitError('the views resolve the parameters to different scene keys')
        check_layer_heights(scenes, names)
        self.latents = [Latent(n, k, first[k]) for n, k in self.resolved]

    def apply(self, values):
        """Set every view's parameters from latent values (key -> Dr.Jit array)."""
        for _, params, _ in self.views:
            for lat in self.latents:
                params[lat.key] = lat.to_param(values[lat.key])
            params.update()

    def loss(self, spp, seed):
        """The mean loss over the views (a Dr.Jit value, differentiable)."""
        import mitsuba as mi
        total = 0.0
        for i, (scene, params, target) in enumerate(self.views):
            img = mi.render(scene, params, seed=seed + 7919 * i, spp=spp)
            total = total + loss_fn(img, target)
        return total / len(self.views)

    def image(self, view, spp, seed):
        import mitsuba as mi
        scene, params, _ = self.views[view]
        return np.array(mi.render(scene, params, seed=seed, spp=spp))[..., :3]


def fit_scene(scene, target, names, iters=100, spp=8, lr=0.05, seed=0, progress=True,
              stop=None, report=False):
    """Fit fakefur parameters ``names`` of loaded scene(s) to linear RGB image(s).

    ``scene`` and ``target`` may be lists (one per view). Adam, with a learning rate
    per kind of parameter (LR_SCALE) falling along a cosine to FINAL_LR of itself; the
    result is the mean of the last AVERAGE_TAIL of the iterates. ``stop()``, if given,
    is asked after an exception (e.g. the render cancelled by Ctrl-C): if it says so,
    the fit ends early with the best parameters so far (``result.interrupted``).
    ``report``: also measure identifiability before and after (result.before/after).
    """
    import drjit as dr
    import mitsuba as mi
    check_ad_variant()
    if iters < 1 or spp < 1:
        raise FitError(f'iters and spp must be >= 1, got {iters} and {spp}')
    scenes = _as_list(scene)
    targets = [np.asarray(t, np.float64) for t in _as_list(target)]
    if len(scenes) != len(targets):
        raise FitError(f'{len(scenes)} scenes but {len(targets)} targets')
    prob = _Problem(scenes, targets, names)
    latents = prob.latents
    opt = mi.ad.Adam(lr=lr)
    for lat in latents:
        opt[lat.key] = lat.init
    base_lr = {lat.key: lr * LR_SCALE[lat.kind] for lat in latents}

    prob.apply(opt)
    averaged = max(iters - max(int(iters * (1 - AVERAGE_TAIL)), 0), 1)
    before = identifiability(prob, spp, seed, averaged) if report else None
    start_img = prob.image(0, spp * 4, seed)
    losses, tail = [], []
    tail_from = max(int(iters * (1 - AVERAGE_TAIL)), 0)
    bar = Progress(iters, 'fit') if progress else None
    interrupted = False
    t0 = time.perf_counter()
    for it in range(iters):
        try:
            frac = it / max(iters - 1, 1)
            scale = FINAL_LR + (1 - FINAL_LR) * 0.5 * (1 + np.cos(np.pi * frac))
            opt.set_learning_rate({k: v * scale for k, v in base_lr.items()})
            prob.apply(opt)
            loss = prob.loss(spp, seed + 1 + it)
            dr.backward(loss)
            opt.step()
            for lat in latents:
                opt[lat.key] = lat.project(opt[lat.key])
            value = float(np.array(loss).ravel()[0])
            snapshot = {lat.key: np.array(opt[lat.key]) for lat in latents}
        except KeyboardInterrupt:
            interrupted = True
        except Exception:
            if stop is None or not stop():
                raise
            interrupted = True
        if interrupted:
            break
        losses.append(value)
        recent = snapshot
        if it >= tail_from:
            tail.append(snapshot)
        if bar:
            try:
                bar.label = f'fit loss {losses[-1]:.4g}'
                bar.step()
            except KeyboardInterrupt:
                interrupted = True
                break
    seconds = time.perf_counter() - t0
    if not losses:
        raise FitError('the fit was interrupted before its first iteration; nothing to write')
    if interrupted or not tail:
        tail = [recent]  # the parameters of the last finished iteration
    # the mean as first + mean offset: values that did not move stay exactly as they were
    mean = {lat.key: type(opt[lat.key])(tail[0][lat.key] + np.mean(
        [t[lat.key] - tail[0][lat.key] for t in tail], axis=0)) for lat in latents}
    prob.apply(mean)
    values = {lat.key: np.array(lat.to_param(mean[lat.key])) for lat in latents}
    after = (identifiability(prob, spp, seed + 2, averaged) if report and not interrupted
             else None)
    fit_img = prob.image(0, spp * 4, seed + 10 ** 6)
    result = FitResult(values, losses, seconds, start_img, fit_img, targets[0], None,
                       [(lat.name, lat.key) for lat in latents])
    result.interrupted = interrupted
    result.before, result.after = before, after
    return result


# -- what the image constrains -----------------------------------------------------

# A parameter whose 3-sigma uncertainty after the fit would exceed this (relative for a
# log parameter, absolute otherwise) is weakly constrained; parameters trade off along
# a direction where the normalised Gauss-Newton curvature falls below 1 - TRADE_OFF
# (for two, a correlation of their curvatures beyond TRADE_OFF).
WEAK = {'log': 0.10, 'unit': 0.03, 'free': 0.05}
TRADE_OFF = 0.95
GRADIENT_RENDERS = 8
MAX_COMPONENTS = 3  # a parameter with more values (a bitmap) is probed as a whole


class Report:
    """What the target image(s) constrain, near the parameters it was measured at.

    ``sigma``: {label: standard deviation of the fitted value (relative for log
    parameters, absolute otherwise) from the gradient's Monte Carlo noise at the fit's
    spp, averaged over the ``averaged`` iterations that make the result}, with every
    other parameter free to compensate; ``trade_offs``: [(parameter names, eigenvalue)]
    for the groups of parameters that trade off (the normalised curvature nearly
    vanishes along a combination of them) and leave one of them weakly constrained;
    ``weak``: labels whose 3 sigma exceed WEAK.
    """

    def __init__(self, sigma, trade_offs, weak, kinds, averaged):
        self.sigma, self.trade_offs, self.weak = sigma, trade_offs, weak
        self.kinds, self.averaged = kinds, averaged

    def _fmt(self, label, x):
        if self.kinds[label] == 'log':
            return f'{100 * x:.3g} %'
        return f'{x:.3g}'

    def lines(self):
        return [f'{label}: +-{self._fmt(label, 3 * s)} (3 sigma)'
                + ('  <- weakly constrained' if label in self.weak else '')
                for label, s in self.sigma.items()]

    def warnings(self):
        w = [' and '.join(f'"{n}"' for n in names) + f' trade off (curvature {lam:.2g} of '
             'its mean along a combination of them): the target constrains that '
             'combination, not each' for names, lam in self.trade_offs]
        w += [f'"{label}" is weakly constrained by the target: +-'
              f'{self._fmt(label, 3 * self.sigma[label])} (3 sigma) after averaging '
              f'{self.averaged} iterations; more views, lights or spp would pin it down'
              for label in self.weak]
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
    import drjit as dr
    import mitsuba as mi
    latents = prob.latents
    jac = []
    for label, i, c in dirs:
        per_view = []
        for v, (scene, params, target) in enumerate(prob.views):
            values = {k: type(x)(x) for k, x in current.items()}
            u = values[latents[i].key]
            dr.enable_grad(u)
            for lat in latents:
                params[lat.key] = lat.to_param(values[lat.key])
            params.update()
            n = np.asarray(latents[i].init).size
            d = np.ones(n, np.float32) if c is None else np.eye(n, dtype=np.float32)[c]
            dr.set_grad(u, type(u)(d) if n > 1 else float(d[0]))
            img = mi.render(scene, params, seed=seed + 97 * v, spp=spp)
            dr.forward_to(img)
            t = np.array(target, np.float64)
            per_view.append(np.array(dr.grad(img), np.float64) / np.sqrt(t * t + REL_EPS))
            dr.disable_grad(u)
        jac.append(per_view)
    prob.apply(current)
    return jac


def _gauss_newton(jac):
    """The Gauss-Newton curvature of the (view-averaged) loss from weighted Jacobians."""
    k = len(jac)
    hess = np.zeros((k, k))
    for a in range(k):
        for b in range(a, k):
            hess[a, b] = hess[b, a] = np.mean([2.0 * np.mean(ja * jb)
                                               for ja, jb in zip(jac[a], jac[b])])
    return hess


def identifiability(prob, spp, seed, averaged=None):
    """What the target constrains at the current parameters.

    H: the Gauss-Newton curvature of the loss (the renders' Jacobians by forward-mode
    AD at 4x the spp); G: the covariance of the loss's gradient at the fit's spp
    (GRADIENT_RENDERS backward passes). A fit that averages ``averaged`` iterates near
    the optimum has covariance H^-1 G H^-1 / averaged (H regularised, so that a
    direction the target does not see comes out unbounded, not zero).
    """
    import drjit as dr
    latents = prob.latents
    averaged = averaged or 1
    current = _current_latents(prob)
    dirs = _directions(latents)

    def along(values, i, c):  # a direction's component of a latent-sized array
        a = np.asarray(values, np.float64).ravel()
        return a.sum() if c is None else a[c]

    jac = _jacobians(prob, current, dirs, spp * 4, seed)
    hess = _gauss_newton(jac)
    k = len(dirs)
    # the gradient's noise at the fit's spp
    grads = []
    for r in range(GRADIENT_RENDERS):
        values = {key: type(x)(x) for key, x in current.items()}
        for x in values.values():
            dr.enable_grad(x)
        prob.apply(values)
        loss = prob.loss(spp, seed + 1009 * (r + 1))
        dr.backward(loss)
        grads.append([along(dr.grad(values[latents[i].key]), i, c) for _, i, c in dirs])
    prob.apply(current)
    gcov = np.atleast_2d(np.cov(np.array(grads).T))
    diag = np.maximum(np.diag(hess), 1e-30)
    reg = hess + np.eye(k) * 1e-9 * diag.max()
    hinv = np.linalg.inv(reg)
    cov = hinv @ gcov @ hinv / averaged
    sigma = {label: float(np.sqrt(max(cov[j, j], 0.0))) for j, (label, _, _) in enumerate(dirs)}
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
    # a trade-off matters where it leaves a parameter weakly constrained
    weak_names = {latents[i].name for label, i, _ in dirs if label in weak}
    groups = [g for g in groups if weak_names & set(g[0])]
    return Report(sigma, groups, weak, kinds, averaged)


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
