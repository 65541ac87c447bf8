"""Backlit: the key light from behind and above, across the hair, rims the back and the
The dict-scene twin of dachshund_backlit.xml; see dachshund.py."""

from fakefur_mi.scenes.dachshund import make_scene as _make_scene


def make_scene(**params):
    return _make_scene('backlit', **params)
