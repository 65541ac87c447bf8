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

from .images import ImageError, read_linear, tonemap, write_exr
from .params import COLOR_PARAMS, FLOAT_PARAMS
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
    def __init__(self, values, losses, seconds, start_img, fit_img, target, scene_path, keys):
        self.values, self.losses, self.seconds = values, losses, seconds
        self.start_img, self.fit_img, self.target = start_img, fit_img, target
        self.scene_path, self.keys = scene_path, keys


def fit(scene_path, target, names, iters=100, spp=8, lr=0.05, defines=None, seed=0,
        progress=True):
    """Fit fakefur parameters ``names`` of the XML scene to ``target`` (path or array).

    The active variant must be an AD RGB one. Returns a FitResult whose ``values``
    maps each scene key to its fitted value (numpy).
    """
    check_ad_variant()
    if not scene_path.endswith('.xml'):
        raise FitError(f'scene "{scene_path}" must be an XML scene (the fit is written '
                       'back as XML)')
    tgt = load_target(target) if isinstance(target, str) else np.asarray(target, np.float64)
    try:
        scene = load_scene(scene_path, defines or {})
    except SceneError as e:
        raise FitError(str(e)) from None
    result = fit_scene(scene, tgt, names, iters, spp, lr, seed, progress)
    result.scene_path = scene_path
    return result


def fit_scene(scene, target, names, iters=100, spp=8, lr=0.05, seed=0, progress=True):
    """Fit fakefur parameters ``names`` of a loaded scene to a linear RGB image."""
    import drjit as dr
    import mitsuba as mi
    check_ad_variant()
    if iters < 1 or spp < 1:
        raise FitError(f'iters and spp must be >= 1, got {iters} and {spp}')
    tgt = np.asarray(target, np.float64)
    w, h = mi.traverse(scene.sensors()[0])['film.size']
    if tgt.shape[:2] != (h, w):
        raise FitError(f'target is {tgt.shape[1]}x{tgt.shape[0]} but the scene renders '
                       f'{w}x{h}')
    params = mi.traverse(scene)
    resolved = resolve(params, names)
    latents = [Latent(n, k, params[k]) for n, k in resolved]
    opt = mi.ad.Adam(lr=lr)
    for lat in latents:
        opt[lat.key] = lat.init
    target_t = mi.TensorXf(tgt.astype(np.float32))

    def apply():
        for lat in latents:
            params[lat.key] = lat.to_param(opt[lat.key])
        params.update()

    apply()
    start_img = np.array(mi.render(scene, params, seed=seed, spp=spp * 4))[..., :3]
    losses = []
    bar = Progress(iters, 'fit') if progress else None
    t0 = time.perf_counter()
    for it in range(iters):
        apply()
        img = mi.render(scene, params, seed=seed + 1 + it, spp=spp)
        loss = loss_fn(img, target_t)
        dr.backward(loss)
        opt.step()
        for lat in latents:
            opt[lat.key] = lat.project(opt[lat.key])
        losses.append(float(np.array(loss).ravel()[0]))
        if bar:
            bar.label = f'fit loss {losses[-1]:.4g}'
            bar.step()
    seconds = time.perf_counter() - t0
    apply()
    fit_img = np.array(mi.render(scene, params, seed=seed + 10 ** 6, spp=spp * 4))[..., :3]
    values = {lat.key: np.array(lat.to_param(opt[lat.key])) for lat in latents}
    return FitResult(values, losses, seconds, start_img, fit_img, tgt, None,
                     [(lat.name, lat.key) for lat in latents])


# -- writing the fitted scene ---------------------------------------------------

def fitted_xml(result, out_path, defines=None):
    """Write the scene with the fitted values in place (bitmaps as EXRs beside it)."""
    tree = ET.parse(result.scene_path)
    root = tree.getroot()
    base = os.path.dirname(os.path.abspath(result.scene_path))
    out_dir = os.path.dirname(os.path.abspath(out_path))
    for k, v in (defines or {}).items():
        for d in root.iter('default'):
            if d.get('name') == k:
                d.set('value', str(v))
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
        if node is not None:
            bsdf.remove(node)
        if name in COLOR_PARAMS and flat.size == 3:
            el = ET.SubElement(bsdf, 'rgb', name=name,
                               value=', '.join(f'{c:.6g}' for c in flat))
        else:
            el = ET.SubElement(bsdf, 'float', name=name, value=f'{flat[0]:.6g}')
        el.tail = '\n'
    # relative paths in the original stay valid from the new location
    for s in root.iter('string'):
        if s.get('name') == 'filename':
            p = s.get('value')
            if not os.path.isabs(p) and not re.match(r'^\$', p):
                s.set('value', os.path.relpath(os.path.join(base, p), out_dir))
    tree.write(out_path, encoding='utf-8', xml_declaration=True)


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
