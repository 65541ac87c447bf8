"""Close-up of the head and shoulder against the sky, where the coat turns edge-on
The dict-scene twin of dachshund_closeup.xml; see dachshund.py."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dachshund import make_scene as _make_scene  # noqa: E402


def make_scene(**params):
    return _make_scene('closeup', **params)
