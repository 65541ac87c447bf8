"""fakefur_mi: Goldman's Fake Fur Rendering (SIGGRAPH 97) as a Mitsuba 3 BSDF.

``import fakefur_mi`` registers the ``fakefur`` BSDF for the active Mitsuba
variant and for every variant set afterwards; it never sets a variant itself.
"""

from __future__ import annotations

from .load import load_dict, load_file, prepare
from .llvm import LLVMError, llvm_problem
from .params import FakeFurError, srgb8_to_linear
from .registry import fakefur_class, register

__version__ = '0.3.0.dev0'
__all__ = ['register', 'fakefur_class', 'srgb8_to_linear', 'FakeFurError', 'LLVMError',
           'llvm_problem', 'load_file', 'load_dict', 'prepare']

register()
