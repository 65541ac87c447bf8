"""Figure 5 of the case study: fur sRGB (218, 165, 32), skin sRGB (255, 140, 0).
The dict-scene twin of dachshund_fig5.xml; see dachshund.py."""

from fakefur_mi.scenes.dachshund import make_scene as _make_scene


def make_scene(**params):
    return _make_scene('fig5', **params)
