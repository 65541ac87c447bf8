"""The case study's Figures 4, 5 and 6, side by side, as ``fakefur figures`` draws them.

Top row: the shipped figure scenes as they render by default (the calibrated
coat, ``dachshund.FIGURE_DENSITY``); bottom row: Table 1 read literally
(``-D density=1``), for comparison. Each panel is captioned with its colours and
coat.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

FIGURES = (('fig4', 'Figure 4'), ('fig5', 'Figure 5'), ('fig6', 'Figure 6'))


def render_figures(res: Optional[tuple[int, int]] = None, spp: Optional[int] = None,
                   seed: int = 0, progress: bool = True) -> np.ndarray:
    """The figure sheet as an 8-bit sRGB array (rows: calibrated coat, Table 1 literal)."""
    from .images import hstack, label_image, tonemap, vstack
    from .scene import prepared_scene, render_passes, shipped_scene
    from .scenes import dachshund
    rows = []
    for density, coat in ((dachshund.FIGURE_DENSITY,
                           f'default coat: D {dachshund.FIGURE_DENSITY:g}'),
                          (1.0, 'Table 1 literally: D 1')):
        panels = []
        for name, title in FIGURES:
            scene, n = prepared_scene(shipped_scene(f'dachshund_{name}.xml'),
                                      {'density': str(density)}, res, spp)
            img = render_passes(scene, n, seed, label=f'{name} D={density:g}',
                                progress=progress)
            hair, skin = dachshund.FIGURES[name]
            panels.append(label_image(tonemap(img), [
                f'{title}: fur sRGB {hair}, skin sRGB {skin}',
                f'{coat}; A_h 0.15, n 100, Kd 0.5, Ks 0.5, Kd_skin 1.0']))
        rows.append(hstack(panels))
    return vstack(rows)
