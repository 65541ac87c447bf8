"""Small helpers shared by the tests: random directions and one-point interactions."""

import drjit as dr
import mitsuba as mi
import numpy as np


def upper(rng, k):
    """k random unit vectors in the upper hemisphere (z >= 0.05 before normalising)."""
    d = rng.normal(size=(k, 3))
    d[:, 2] = np.abs(d[:, 2]) + 0.05
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def point_interaction(wi, n=(0.0, 0.0, 1.0)):
    """A one-point SurfaceInteraction with shading normal n (world) and local wi."""
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.sh_frame = mi.Frame3f(mi.Vector3f(*[float(c) for c in n]))
    si.n = si.sh_frame.n
    si.wi = mi.Vector3f(*[float(c) for c in wi])
    return si
