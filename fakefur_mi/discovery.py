"""The module that Mitsuba's plugin discovery imports (3.10, the ``mitsuba`` entry point).

Mitsuba 3.10 imports the module an entry point of the ``mitsuba`` group names the first
time a variant becomes active, and reloads it after every later variant change (PR
#1943). Importing or reloading this module registers fakefur's plugins for the active
variant (and, once, for every variant set later: ``registry.register``). With Mitsuba
3.9, ``import fakefur_mi`` does the same.
"""

from __future__ import annotations

from .registry import register

register()
