"""Close-up of the head and shoulder against the sky, where the coat turns edge-on, with
the fur layer past the skin (a soft rim of hair beyond the outline).
The dict-scene twin of dachshund_closeup.xml; see dachshund.py."""

from fakefur_mi.scenes.dachshund import make_scene as _make_scene


def make_scene(**params):
    return _make_scene('closeup', **params)
