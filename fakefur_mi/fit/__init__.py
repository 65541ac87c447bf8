"""Fit fakefur parameters to a picture by differentiable rendering.

``fit(scene, target, names, FitOptions(...))`` renders an XML scene in an AD variant,
compares it with a target image (relative L2 in linear space; a PNG target is decoded
from sRGB) and fits the named fakefur parameters; ``fit_scene`` does the same on loaded
scenes. Each parameter keeps to its valid range: colours and the [0, 1] parameters are
clamped after every step; the unbounded positive ones (density, hair_area, exponent,
length, radii) are fitted as logarithms, so that their steps are relative. Constant and
bitmap-textured parameters both work (a bitmap's texels are the unknowns).

One module a part, each importing only those above it in this list:

- :mod:`.problem`: the views, the latents, the loss and the (frozen) renders;
- :mod:`.probes`: Jacobians, curvature, gradient samples, paired loss gaps;
- :mod:`.loop`: Adam, its schedule and the plateau rule;
- :mod:`.global_stage`: short fits from a grid of starts on a log scale;
- :mod:`.polish`: the Gauss-Newton step from the loop's averaged tail;
- :mod:`.report`: what the target constrains (a Report);
- :mod:`.run`: the options, the stages in order, the result;
- :mod:`.written_scene`: the fitted values written into the scene's XML;
- :mod:`.plots`: the loss and the images.
"""

from __future__ import annotations

from .plots import plot_fit, pyplot
from .polish import EXTEND_MAX
from .problem import FITTABLE, FitError, load_target
from .report import Report, identifiability
from .run import FitOptions, FitResult, fit, fit_scene
from .written_scene import fitted_xml

__all__ = ['fit', 'fit_scene', 'FitOptions', 'FitResult', 'FitError', 'fitted_xml', 'plot_fit',
           'pyplot', 'Report', 'identifiability', 'load_target', 'FITTABLE', 'EXTEND_MAX']
