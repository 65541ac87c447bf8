"""Registration of the fakefur plugins with Mitsuba, for every variant.

``mi.BSDF`` is bound when a class is defined, so each variant gets its own
class, built when that variant becomes active.
"""

from __future__ import annotations

from typing import Optional

import mitsuba as mi

from .plugins.fakefur import make_fakefur_class
from .plugins.fakefur_herd import make_herd_texture_class
from .plugins.fakefur_hybrid import make_hybrid_texture_class
from .plugins.fakefur_shell import make_shell_class
from .plugins.fakefur_strand import make_strand_class

PLUGINS = {'fakefur': make_fakefur_class, 'fakefur_strand': make_strand_class,
           'fakefur_shell': make_shell_class}
TEXTURES = {'fakefur_hybrid': make_hybrid_texture_class, 'fakefur_herd': make_herd_texture_class}

_callback_installed = False
_classes: dict[tuple[str, str], type] = {}


def _polarized_factory(props: mi.Properties) -> mi.BSDF:
    raise RuntimeError(f'fakefur: polarized variants are not supported '
                       f'(active: {mi.variant()}); use an _rgb, _spectral or _mono one')


def register_variant() -> None:
    """Register the plugins for the active variant (no-op with no variant set)."""
    variant = mi.variant()
    if variant is None:
        return
    for name, make in PLUGINS.items():
        if 'polarized' in variant:
            mi.register_bsdf(name, _polarized_factory)
            continue
        if (variant, name) not in _classes:
            _classes[(variant, name)] = make(mi)
        cls = _classes[(variant, name)]
        mi.register_bsdf(name, lambda props, cls=cls: cls(props))
    for name, make in TEXTURES.items():
        if (variant, name) not in _classes:
            _classes[(variant, name)] = make(mi)
        cls = _classes[(variant, name)]
        mi.register_texture(name, lambda props, cls=cls: cls(props))


def _on_variant_change(old: Optional[str], new: Optional[str]) -> None:
    if new is not None:
        register_variant()


def register() -> None:
    """Register fakefur for the active variant and for every variant set later.

    Safe to call more than once; ``import fakefur_mi`` calls it.
    """
    global _callback_installed
    if not _callback_installed:
        mi.detail.add_variant_callback(_on_variant_change)
        _callback_installed = True
    register_variant()


def fakefur_class(name: str = 'fakefur') -> type:
    """The class of plugin ``name`` (fakefur, fakefur_strand, fakefur_shell, fakefur_hybrid,
    fakefur_herd) in the active variant."""
    register_variant()
    return _classes[(mi.variant(), name)]
