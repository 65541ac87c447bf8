"""Image error metrics for fake fur against real fur (linear sRGB images, HxWx3).

- ``rel_mse``: mean of (a - r)^2 / (r^2 + EPS), per channel and pixel;
- ``ciede2000``: mean CIEDE2000 colour difference, linear sRGB -> XYZ -> CIELAB
  (D65) through colour-science, with the reference's white taken as 1;
- ``flip``: mean HDR-FLIP (NVIDIA's flip-evaluator), or None where it is not installed.
All take an optional boolean mask (HxW) of the pixels to count.
"""

from __future__ import annotations

import warnings
from typing import Optional

import numpy as np

EPS = 1e-2


def _masked(x: np.ndarray, mask: Optional[np.ndarray]) -> np.ndarray:
    return x if mask is None else x[mask]


def rel_mse(test: np.ndarray, ref: np.ndarray, mask: Optional[np.ndarray] = None) -> float:
    e = (np.asarray(test, np.float64) - ref) ** 2 / (np.asarray(ref, np.float64) ** 2 + EPS)
    return float(np.mean(_masked(e, mask)))


def lab(img: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        import colour
        xyz = colour.RGB_to_XYZ(np.clip(np.asarray(img, np.float64), 0, None),
                                colour.RGB_COLOURSPACES['sRGB'], apply_cctf_decoding=False)
        return colour.XYZ_to_Lab(
            xyz, colour.CCS_ILLUMINANTS['CIE 1931 2 Degree Standard Observer']['D65'])


def ciede2000(test: np.ndarray, ref: np.ndarray,
              mask: Optional[np.ndarray] = None) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        import colour
        d = colour.delta_E(lab(test), lab(ref), method='CIE 2000')
    return float(np.mean(_masked(d, mask)))


def flip(test: np.ndarray, ref: np.ndarray,
         mask: Optional[np.ndarray] = None) -> Optional[float]:
    try:
        import flip_evaluator
    except ImportError:
        return None
    err, _, _ = flip_evaluator.evaluate(np.ascontiguousarray(ref, np.float32),
                                        np.ascontiguousarray(test, np.float32), 'HDR',
                                        applyMagma=False)
    return float(np.mean(_masked(np.asarray(err), mask)))
