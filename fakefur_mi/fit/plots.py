"""The fit's plot: the loss against the iteration, and target, start and fit."""

from __future__ import annotations

from types import ModuleType

import numpy as np

from ..images import tonemap
from .problem import FitError
from .run import FitResult


def pyplot() -> ModuleType:
    """matplotlib's pyplot (Agg), or FitError naming the extra that brings it."""
    try:
        import matplotlib
    except ImportError:
        raise FitError('fakefur fit draws its plot with matplotlib, which is not installed: '
                       'pip install "fakefur_mi[fit]"') from None
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_fit(result: FitResult, out_png: str) -> None:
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
