"""Parameters of the fakefur model: names, defaults, ranges, and load-time checks.

The tables here are the single source for the BSDF's parameter parsing, its
error messages and the documentation; MODEL.md is where they come from.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import NamedTuple, Optional, TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


class Param(NamedTuple):
    """One float parameter: its default and range, how a fit moves it, its doc."""
    default: Optional[float]   # None: no default (the geometry trio)
    lo: Optional[float]        # None: no bound
    hi: Optional[float]
    fit: str                   # 'log': positive, relative steps; 'unit': clamped to [0, 1];
    #                            'free': unconstrained
    doc: str                   # symbol and meaning, as the documentation tables give them


# The one table of the model's float parameters (MODEL.md): the BSDF's parsing and
# range checks, the fit's transforms and the documentation tables all come from it
# (tests/test_params.py checks the docs against it).
FLOAT_PARAMS = {
    'kd': Param(0.5, 0.0, None, 'unit', 'K_d, hair diffuse coefficient'),
    'ks': Param(0.5, 0.0, None, 'unit', 'K_s, hair highlight coefficient'),
    'exponent': Param(20.0, 0.0, None, 'log', 'p >= 0, highlight exponent'),
    'kd_skin': Param(1.0, 0.0, None, 'unit', 'K_skin, skin diffuse coefficient'),
    'density': Param(1.0, 0.0, None, 'log', 'D >= 0, hairs per unit skin area'),
    'hair_area': Param(0.15, 0.0, None, 'log', 'A_h >= 0, side-on silhouette area of one hair'),
    'length': Param(None, 0.0, None, 'log', 'l >= 0, hair length (with the radii, instead of '
                    'hair_area: A_h = l (r_b + r_t))'),
    'radius_base': Param(None, 0.0, None, 'log', 'r_b >= 0, hair radius at the root'),
    'radius_tip': Param(None, 0.0, None, 'log', 'r_t >= 0, hair radius at the tip'),
    'shadow': Param(0.5, 0.0, 1.0, 'unit', 's in [0, 1], hair-on-hair shadowing'),
    'reflect': Param(1.0, 0.0, None, 'unit', 'rho_r, back-scattering weight of a hair'),
    'transmit': Param(1.0, 0.0, None, 'unit', 'rho_t, forward-scattering weight of a hair'),
    'surface_attenuation': Param(1.0, 0.0, 1.0, 'unit', 'd in [0, 1], darkening where the '
                                 'skin turns from the light'),
    'surface_cos_min': Param(0.0, None, None, 'free', 'w_min <= w_max, N.L where that '
                             'darkening starts to fade'),
    'surface_cos_max': Param(0.25, None, None, 'free', 'w_max, N.L where it has faded'),
    'spread': Param(0.0, 0.0, 30.0, 'free', 'sigma, degrees in [0, 30]: the spread of the '
                    'hairs\' directions about the tangent (0: all along it)'),
    'lift': Param(20.0, 0.0, 90.0, 'free', 'degrees in [0, 90]: with tangent_space "comb", '
                  'the angle of the hair out of the skin'),
}

# Colour parameters: name -> (default: an sRGB 8-bit triple or a float, doc). Fitted
# clamped to [0, 1].
COLOR_PARAMS = {
    'hair_color': ((209, 146, 117), 'C_h, colour of the hair'),
    'skin_color': ((255, 182, 193), 'C_s, colour of the skin'),
    'specular_color': (1.0, 'C_p, colour of the hair highlight'),
}

GEOMETRY_PARAMS = ('length', 'radius_base', 'radius_tip')
# the coat's parameters that set the fur layer's height h = l max(T.N, z_min) (over
# curved skin, the hairs' climb): the loaders grow the shell from them once
LAYER_HEIGHT_PARAMS = ('length', 'lift', 'tangent', 'curvature', 'curvature_shear')
DEFAULT_TANGENT = (1.0, 1.0, 3.0)
DEFAULT_HAIR_COUNT = 100
# local: T in the shading frame; world: T in world space; comb: T is a world-space comb
# direction, projected into the skin and lifted out of it by "lift" degrees.
TANGENT_SPACES = ('local', 'world', 'comb')
DEFAULT_TANGENT_SPACE = 'local'
# Multiple scattering (docs/MODEL.md): the light the single-scattering model loses
# comes back; false gives Goldman's model exactly.
DEFAULT_MULTIPLE_SCATTERING = True
# The hair's shadow (docs/MODEL.md, "The shadow at depth"): depth, the first hair seen at
# its depth in the coat and the light's way from there; goldman, Goldman's 1 - s alpha(L).
HAIR_SHADOWS = ('depth', 'goldman')
DEFAULT_HAIR_SHADOW = 'depth'


def default_text(name: str) -> str:
    """A parameter's default as the documentation tables write it."""
    if name in COLOR_PARAMS:
        d = COLOR_PARAMS[name][0]
        return f'sRGB {d}' if isinstance(d, tuple) else f'{d:g}'
    if name == 'hair_count':
        return str(DEFAULT_HAIR_COUNT)
    if name == 'tangent':
        return '(' + ', '.join(f'{c:g}' for c in DEFAULT_TANGENT) + ')'
    if name == 'tangent_space':
        return DEFAULT_TANGENT_SPACE
    if name == 'multiple_scattering':
        return 'true' if DEFAULT_MULTIPLE_SCATTERING else 'false'
    if name == 'hair_shadow':
        return DEFAULT_HAIR_SHADOW
    if name in ('shell', 'curved', 'hybrid'):
        return 'false'
    if name in ('curvature', 'curvature_shear'):
        return '(0, 0, 0)'
    if name == 'hair_divergence':
        return '0'
    d = FLOAT_PARAMS[name].default
    return 'none' if d is None else f'{d:g}'


ALL_PARAMS = tuple(COLOR_PARAMS) + tuple(FLOAT_PARAMS) + ('hair_count', 'tangent',
                                                          'tangent_space',
                                                          'multiple_scattering',
                                                          'hair_shadow', 'shell',
                                                          'hybrid',
                                                          'curved', 'curvature',
                                                          'curvature_shear',
                                                          'hair_divergence')


class FakeFurError(ValueError):
    """A fakefur parameter has a bad value; the message names it and its range."""



def shape_name(shape: mi.Shape) -> str:
    """A shape as messages name it: 'shape "dog"' by its id, or 'the unnamed mesh'
    (sphere, rectangle, ...) where it has none, as shapes in XML often do."""
    if shape.id():
        return f'shape "{shape.id()}"'
    kind = shape.class_name()
    return 'the unnamed ' + ('mesh' if kind.endswith('Mesh') else kind.lower())

def is_coat(bsdf: Optional[mi.BSDF]) -> bool:
    """Whether ``bsdf`` is a ``fakefur`` coat (of any variant): the BSDF says so with
    ``is_fur_coat``, so that what prepares a scene need not import the plugin."""
    return getattr(bsdf, 'is_fur_coat', False) is True


def describe_range(lo: Optional[float], hi: Optional[float]) -> str:
    if lo is not None and hi is not None:
        return f'in [{lo:g}, {hi:g}]'
    if lo is not None:
        return f'>= {lo:g}'
    return f'<= {hi:g}'


def check_range(name: str, lo: Optional[float], hi: Optional[float], vmin: float,
                vmax: float, what: str = 'value') -> None:
    """Raise FakeFurError if [vmin, vmax] leaves [lo, hi] (or is not finite)."""
    if not (math.isfinite(vmin) and math.isfinite(vmax)):
        raise FakeFurError(f'fakefur: "{name}" must be finite, got a {what} of '
                           f'{vmin if not math.isfinite(vmin) else vmax:g}')
    bad = vmin if (lo is not None and vmin < lo) else None
    if bad is None and hi is not None and vmax > hi:
        bad = vmax
    if bad is not None:
        raise FakeFurError(f'fakefur: "{name}" must be {describe_range(lo, hi)}, '
                           f'got a {what} of {bad:g}')


def check_hair_count(n: float) -> None:
    if not (math.isfinite(n) and (n == 0 or n >= 1)):
        raise FakeFurError(f'fakefur: "hair_count" must be 0 (the n -> infinity limit) '
                           f'or >= 1, got {n:g}')


def check_hair_shadow(kind: str) -> None:
    if kind not in HAIR_SHADOWS:
        raise FakeFurError(f'fakefur: "hair_shadow" must be one of '
                           f'{", ".join(HAIR_SHADOWS)}, got "{kind}"')


def check_tangent_space(space: str) -> None:
    if space not in TANGENT_SPACES:
        raise FakeFurError(f'fakefur: "tangent_space" must be one of '
                           f'{", ".join(TANGENT_SPACES)}, got "{space}"')


def check_surface_cos(lo: float, hi: float) -> None:
    if lo > hi:
        raise FakeFurError(f'fakefur: "surface_cos_min" ({lo:g}) must be <= '
                           f'"surface_cos_max" ({hi:g})')


@functools.lru_cache(maxsize=None)
def srgb8_to_linear(r: float, g: float, b: float) -> tuple[float, ...]:
    """Linear RGB of an 8-bit sRGB colour (IEC 61966-2-1, through colour-science)."""
    import numpy as np
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # colour warns about optional scipy/matplotlib
        import colour
        lin = colour.cctf_decoding(np.array([r, g, b], dtype=np.float64) / 255.0,
                                   function='sRGB')
    return tuple(float(c) for c in lin)
