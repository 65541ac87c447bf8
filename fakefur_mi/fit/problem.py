"""The problem a fit solves: the views, the parameters it fits, and their latents.

A fit renders one or more views (a scene and its target image) and fits parameters
of their fakefur coats that all views share. :class:`Problem` holds the views, the
latent variable behind each fitted parameter (:class:`Latent`: how it moves, and its
map back to the scene), the loss (:func:`loss_fn`), and the renders every stage takes:
the decorrelated gradient, forward-mode derivatives and primal losses, each a frozen
replay (``dr.freeze``) where Dr.Jit can record it. ``Problem.timings`` keeps the seconds
of the parts of this fit, for the benchmarks.
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence, TYPE_CHECKING, TypeAlias

import numpy as np

from ..images import ImageError, read_linear
from ..params import COLOR_PARAMS, FLOAT_PARAMS, LAYER_HEIGHT_PARAMS, is_coat, shape_name

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


# latent values by scene key: Dr.Jit arrays (the variant's) or numpy arrays
Latents: TypeAlias = dict[str, Any]
# a direction of the polish and the report: (label, latent index, component; None: all)
Direction: TypeAlias = tuple[str, int, Optional[int]]
# per direction, per view: the render's weighted derivative (H, W, C)
Jacobians: TypeAlias = list[list[np.ndarray]]

FITTABLE = tuple(COLOR_PARAMS) + tuple(FLOAT_PARAMS)
NOT_DIFFERENTIABLE = ('hair_count', 'tangent_space')
REL_EPS = 1e-2


class FitError(ValueError):
    """Bad input to a fit: one line naming the problem."""


def load_target(path: str) -> np.ndarray:
    """A target image as linear RGB float (H, W, 3): EXR as is, PNG decoded from sRGB."""
    try:
        return read_linear(path)
    except ImageError as e:
        raise FitError(f'target {e}') from None


def fakefur_prefixes(params: mi.SceneParameters) -> list[str]:
    """Traversal prefixes of the scene's fakefur BSDFs (they alone expose hair_count)."""
    # in the scene's order, not sorted: an unnamed shape's key holds an address, which
    # differs between loads of the same scene (the views of a fit)
    return [k[:-len('.hair_count')] for k in params.keys() if k.endswith('.hair_count')]


def resolve(params: mi.SceneParameters, names: Sequence[str]) -> list[tuple[str, str]]:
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

    def __init__(self, name: str, key: str, value: Any) -> None:
        import drjit as dr
        self.name, self.key = name, key
        self.lo: Optional[float]
        self.hi: Optional[float]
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

    def to_param(self, u: Any) -> Any:
        import drjit as dr
        if self.kind == 'log':
            return dr.exp(u)
        return u

    def project(self, u: Any) -> Any:
        import drjit as dr
        if self.kind == 'log':
            return dr.clip(u, -14.0, 14.0)
        if self.lo is not None:
            u = dr.maximum(u, self.lo)
        if self.hi is not None:
            u = dr.minimum(u, self.hi)
        return u


def loss_fn(img: mi.TensorXf, target: mi.TensorXf) -> mi.Float:
    """Relative L2 in linear space: mean (img - target)^2 / (target^2 + REL_EPS)."""
    import drjit as dr
    return dr.mean(dr.square(img - target) / (dr.square(target) + REL_EPS), axis=None)


def check_ad_variant() -> None:
    import mitsuba as mi
    v = mi.variant()
    if v is None or '_ad_' not in v:
        raise FitError(f'fitting needs an AD variant (llvm_ad_rgb, cuda_ad_rgb); the '
                       f'active one is {v}')
    if not (v.endswith('_rgb')):
        raise FitError(f'fitting compares RGB images; use an _ad_rgb variant, not {v}')


def as_list(x: Any) -> list[Any]:
    return list(x) if isinstance(x, (list, tuple)) else [x]


COARSE_FACTOR = 4
COARSE_MIN = 16


def check_layer_heights(scenes: Sequence[mi.Scene], names: Sequence[str]) -> None:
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


class Problem:
    """The views (scene, parameters, target) and the latents that they share."""

    def __init__(self, scenes: Sequence[mi.Scene], targets: Sequence[np.ndarray],
                 names: Sequence[str]) -> None:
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
        # frozen steps by (kind, spp, film size)
        self.frozen: dict[tuple[Any, ...], Callable[..., Any]] = {}
        self.traced = False
        # seconds of this fit's parts, by name, for the benchmarks
        self.timings: dict[str, float] = {}

    def coarse_factor(self) -> int:
        """The largest factor <= COARSE_FACTOR that divides every view's film and leaves
        it at least COARSE_MIN pixels across, or 1 (a film with a crop window stays whole)."""
        for f in range(COARSE_FACTOR, 1, -1):
            if all(size == crop and offset == [0, 0] and size[0] % f == 0 and size[1] % f == 0
                   and min(size) // f >= COARSE_MIN for size, crop, offset in self.full):
                return f
        return 1

    def set_resolution(self, f: int) -> None:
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

    def apply(self, values: Latents) -> None:
        """Set every view's parameters from latent values (key -> Dr.Jit array)."""
        import drjit as dr
        for (_, params, _), keys in zip(self.views, self.keys):
            for lat in self.latents:
                p = lat.to_param(self._latent(lat, values))
                if not dr.grad_enabled(p):
                    dr.make_opaque(p)   # as _leaves: no constant compiled in
                params[keys[lat.key]] = p
            params.update()

    def decorrelated(self, spp: int, seed: int) -> tuple[mi.Float, mi.Float]:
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

    def _frozen(self, kind: str, spp: int,
                body: Callable[..., Any]) -> Optional[Callable[..., Any]]:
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

    def _run(self, kind: str, spp: int, body: Callable[..., Any], seed: int,
             leaves: Optional[list[dict[str, Any]]] = None) -> Any:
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
    def _latent(lat: Latent, values: Latents) -> Any:
        """values[lat.key] as the latent's Dr.Jit type (numpy arrays converted)."""
        import drjit as dr
        v = values[lat.key]
        return v if dr.is_array_v(v) else type(lat.init)(np.asarray(v, np.float32))

    def _leaves(self, values: Latents) -> list[dict[str, Any]]:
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

    def derivatives(self, values: Latents, tangent: Latents, spp: int,
                    seed: int) -> list[np.ndarray]:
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

        def body(scenes: list[mi.Scene], targets: list[mi.TensorXf], seed: mi.UInt32,
                 leaves: Optional[list[dict[str, Any]]]) -> list[Any]:
            imgs = [mi.render(scene, params, seed=seed + 97 * v, spp=spp)
                    for v, (scene, params, _) in enumerate(self.views)]
            dr.forward_to(*imgs)
            return [dr.grad(img) for img in imgs]

        return [np.array(g, np.float64)
                for g in self._run('derivatives', spp, body, seed, leaves)]

    def gradient(self, values: Latents, spp: int, seed: int) -> tuple[mi.Float, Latents]:
        """(loss, {key: d loss / d latent}) at latent values (key -> Dr.Jit array): the
        loss and gradient of ``decorrelated`` from one frozen replay of its renders and
        their backward pass. Each view's parameters are set as leaves
        outside the frozen function; the gradient comes back to the latents by the chain
        rule of Latent.to_param."""
        import drjit as dr
        leaves = self._leaves(values)

        def body(scenes: list[mi.Scene], targets: list[mi.TensorXf], seed: mi.UInt32,
                 leaves: Optional[list[dict[str, Any]]]
                 ) -> tuple[Any, list[dict[str, Any]]]:
            loss, surrogate = self.decorrelated(spp, seed)
            dr.backward(surrogate)
            assert leaves is not None  # gradient() hands them in
            return loss, [{k: dr.grad(p) for k, p in mine.items()} for mine in leaves]

        loss, grads = self._run('gradient', spp, body, seed, leaves)
        out = {}
        for lat in self.latents:
            g = sum(per_view[lat.key] for per_view in grads)
            if lat.kind == 'log':  # d exp(u) / du = exp(u)
                g = g * dr.exp(dr.detach(self._latent(lat, values)))
            out[lat.key] = type(lat.init)(g)
        return loss, out

    def primal_loss(self, spp: int, seed: int) -> float:
        """The mean loss over the views from one render each, no AD (frozen)."""
        import drjit as dr
        import mitsuba as mi

        def body(scenes: list[mi.Scene], targets: list[mi.TensorXf], seed: mi.UInt32,
                 leaves: Optional[list[dict[str, Any]]]) -> mi.Float:
            total = 0.0
            with dr.suspend_grad():
                for v, (scene, params, target) in enumerate(self.views):
                    img = mi.render(scene, params, seed=seed + 7919 * v, spp=spp)
                    total = total + loss_fn(img, target)
            return total / len(self.views)

        return float(np.array(self._run('primal', spp, body, seed)).ravel()[0])

    def image(self, view: int, spp: int, seed: int) -> np.ndarray:
        import mitsuba as mi
        scene, params, _ = self.views[view]
        return np.array(mi.render(scene, params, seed=seed, spp=spp))[..., :3]


def _indices(x: Any) -> list[int]:
    """The JIT and AD variable indices that hold a Dr.Jit value (one pair per lane
    array): two values with equal indices are the same variables."""
    import drjit as dr
    if dr.is_tensor_v(x):
        return _indices(x.array)
    if dr.depth_v(x) > 1:
        return [i for c in x for i in _indices(c)]
    return [x.index, x.index_ad]
