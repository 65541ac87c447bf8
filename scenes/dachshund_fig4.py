"""Figure 4 of the case study: fur sRGB (209, 146, 117), skin sRGB (255, 182, 193).
The dict-scene twin of dachshund_fig4.xml; see dachshund.py."""

from fakefur_mi.scenes.dachshund import make_scene as _make_scene


def make_scene(**params):
    return _make_scene('fig4', **params)
