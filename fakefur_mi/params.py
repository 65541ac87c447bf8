"""Parameters of the fakefur model: names, defaults, ranges, and load-time checks.

The tables here are the single source for the BSDF's parameter parsing, its
error messages and the documentation; MODEL.md is where they come from.
"""

import functools
import math
import warnings

# name -> (default, lower bound, upper bound); None = no default / no bound.
FLOAT_PARAMS = {
    'kd': (0.5, 0.0, None),
    'ks': (0.5, 0.0, None),
    'exponent': (20.0, 0.0, None),
    'kd_skin': (1.0, 0.0, None),
    'density': (1.0, 0.0, None),
    'hair_area': (0.15, 0.0, None),
    'length': (None, 0.0, None),
    'radius_base': (None, 0.0, None),
    'radius_tip': (None, 0.0, None),
    'shadow': (0.5, 0.0, 1.0),
    'reflect': (1.0, 0.0, None),
    'transmit': (1.0, 0.0, None),
    'surface_attenuation': (1.0, 0.0, 1.0),
    'surface_cos_min': (0.0, None, None),
    'surface_cos_max': (0.25, None, None),
}

# Colour parameters: name -> default (sRGB 8-bit triple, or a float).
COLOR_PARAMS = {
    'hair_color': (209, 146, 117),
    'skin_color': (255, 182, 193),
    'specular_color': 1.0,
}

GEOMETRY_PARAMS = ('length', 'radius_base', 'radius_tip')
DEFAULT_TANGENT = (1.0, 1.0, 3.0)
DEFAULT_HAIR_COUNT = 100
TANGENT_SPACES = ('local', 'world')


class FakeFurError(ValueError):
    """A fakefur parameter has a bad value; the message names it and its range."""


def describe_range(lo, hi):
    if lo is not None and hi is not None:
        return f'in [{lo:g}, {hi:g}]'
    if lo is not None:
        return f'>= {lo:g}'
    return f'<= {hi:g}'


def check_range(name, lo, hi, vmin, vmax, what='value'):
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


def check_hair_count(n):
    if not (math.isfinite(n) and (n == 0 or n >= 1)):
        raise FakeFurError(f'fakefur: "hair_count" must be 0 (the n -> infinity limit) '
                           f'or >= 1, got {n:g}')


def check_tangent_space(space):
    if space not in TANGENT_SPACES:
        raise FakeFurError(f'fakefur: "tangent_space" must be one of '
                           f'{", ".join(TANGENT_SPACES)}, got "{space}"')


def check_surface_cos(lo, hi):
    if lo > hi:
        raise FakeFurError(f'fakefur: "surface_cos_min" ({lo:g}) must be <= '
                           f'"surface_cos_max" ({hi:g})')


@functools.lru_cache(maxsize=None)
def srgb8_to_linear(r, g, b):
    """Linear RGB of an 8-bit sRGB colour (IEC 61966-2-1, through colour-science)."""
    import numpy as np
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # colour warns about optional scipy/matplotlib
        import colour
        lin = colour.cctf_decoding(np.array([r, g, b], dtype=np.float64) / 255.0,
                                   function='sRGB')
    return tuple(float(c) for c in lin)
