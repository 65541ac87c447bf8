"""Backlit: the key light from behind and above, across the hair, rims the back and the
The dict-scene twin of dachshund_backlit.xml; see dachshund.py."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dachshund import make_scene as _make_scene  # noqa: E402


def make_scene(**params):
    return _make_scene('backlit', **params)
