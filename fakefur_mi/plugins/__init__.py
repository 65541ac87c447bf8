"""The plugins of fakefur_mi, one per file.

Each file defines its plugin's methods as a plain class and a ``make_*_class(mi)``
that makes them a class of the active variant (:func:`variant_class`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any


if TYPE_CHECKING:
    # what the type checker sees as the base of the plain classes: the variant's mi.BSDF
    # or mi.Texture, whose methods (id, m_flags, ...) they call
    PluginBase = Any
else:
    PluginBase = object


def variant_class(base: type, methods: type, name: str) -> type:
    """A subclass of ``base`` (the active variant's ``mi.BSDF`` or ``mi.Texture``) named
    ``name`` with the methods of the plain class ``methods``. Mitsuba binds a variant's
    classes when it is set, so each variant gets a class of its own; nanobind's classes
    take a single base, so the methods are copied rather than mixed in."""
    ns = {k: v for k, v in vars(methods).items() if k not in ('__dict__', '__weakref__')}
    ns['__qualname__'] = name
    return type(name, (base,), ns)
