"""Loading a scene with fur: Mitsuba's loaders, then the preparation its coats ask for.

:func:`load_file` and :func:`load_dict` are ``mi.load_file`` and ``mi.load_dict``
followed by :func:`prepare`, which the ``fakefur`` command, the fit, the live view and
``fakefur layer`` call too. What a scene passes through, in order (docs/design-notes.md,
"The package's floors and the scene path"):

1. Mitsuba loads it: each coat is made by ``fakefur_mi/plugins/fakefur.py``.
2. The furred shapes are found once, and each is checked once: a mesh that cannot show
   its coat (fakefur_mi/mesh.py), a tangent that reads an attribute the mesh lacks
   (the coat's ``check_shape``), a local tangent that would speckle (a warning).
3. Coats with ``curved`` get their skin's curvature (fakefur_mi/curvature.py).
4. Coats with ``hybrid`` get strands where the first sensor resolves single hairs
   (fakefur_mi/hybrid.py), and the fake fur the rest of the density.
5. Coats with ``shell`` get the fur layer's shell (fakefur_mi/shells.py), and the
   integrator one that passes its null transmission.
6. The same objects, with what 4 and 5 grew, in a new ``mi.Scene``.

A scene without a coat that asks for 4 or 5 is returned as it is.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence

import mitsuba as mi

from .curvature import with_curvature
from .hybrid import hybrid_strands
from .mesh import check_furred_mesh
from .params import is_coat, shape_name
from .shells import shell_shape, volumetric


# -- 2. the furred shapes, checked once -------------------------------------------

def furred(scene: mi.Scene) -> list[tuple[mi.Shape, mi.BSDF]]:
    """(shape, coat) for every shape of ``scene`` with a fakefur coat, each checked: a
    mesh that cannot show its coat and a tangent attribute the mesh lacks raise
    FakeFurError (one line); a local tangent on a mesh without UVs is warned about."""
    pairs = [(s, s.bsdf()) for s in scene.shapes() if is_coat(s.bsdf())]
    said = set()
    for shape, coat in pairs:
        check_furred_mesh(shape)  # before any curvature, shell or strand is grown
        coat.check_shape(shape)
        if (coat.tangent_space == 'local' and shape.is_mesh()
                and not shape.has_vertex_texcoords() and id(coat) not in said):
            said.add(id(coat))
            warn_about_speckle(shape)
    return pairs


def warn_about_speckle(shape: mi.Shape) -> None:
    """Warn that the coat's default ``local`` tangent on ``shape``, a mesh without UVs,
    follows dp/du, which jumps from triangle to triangle: the coat speckles
    (docs/user-guide.md, "Fur on your own mesh")."""
    mi.Log(mi.LogLevel.Warn,
           f'fakefur: {shape_name(shape)} has no UVs, so its coat\'s tangent in the '
           '"local" frame follows dp/du, which jumps from triangle to triangle: the '
           'coat speckles. Comb the hair instead: tangent_space "comb" with a comb '
           'direction, or a field from "fakefur comb MESH -o OUT.ply" read with '
           'tangent_space "world"')


# -- 6. the same objects in a new scene -------------------------------------------

def rebuilt(scene: mi.Scene, integrator: mi.Integrator,
            added: Sequence[tuple[str, mi.Shape]]) -> mi.Scene:
    """A new ``mi.Scene`` of ``scene``'s sensors, emitters and shapes, ``integrator``,
    and the (name, shape) pairs ``added``; each object under its own id where it has
    one: Mitsuba renames a loaded object to its key, and the ids are what the view's
    controls and the user's code find."""
    d = {'type': 'scene', integrator.id() or 'integrator': integrator}
    ids = set(d)

    def key(obj: mi.Object, fallback: str) -> str:
        k = obj.id() if obj.id() and obj.id() not in ids else fallback
        ids.add(k)
        return k

    for i, sensor in enumerate(scene.sensors()):
        d[key(sensor, f'sensor_{i}')] = sensor
    for i, emitter in enumerate(scene.emitters()):
        if not (emitter.flags() & int(mi.EmitterFlags.Surface)):
            d[key(emitter, f'emitter_{i}')] = emitter  # area lights come with their shapes
    for i, shape in enumerate(scene.shapes()):
        d[key(shape, f'shape_{i}')] = shape
    for name, shape in added:
        while name in d:
            name += '_'
        d[name] = shape
    return mi.load_dict(d)


# -- the whole preparation ---------------------------------------------------------

def prepare(scene: mi.Scene, source: Optional[Callable[[], mi.Scene]] = None,
            workdir: Optional[str] = None) -> mi.Scene:
    """``scene`` prepared for its coats (the module's steps 2-6): checked, curved skin
    given its curvature, the hybrid's strands grown (in a scalar variant split on
    ``source()``, the scene loaded again in its JIT twin; their files kept in
    ``workdir`` where it is given), the fur layer's shells grown; a new scene of the
    same objects where strands or shells were grown, ``scene`` itself where none
    were."""
    pairs = furred(scene)
    with_curvature(scene)  # also where no shape holds a coat: an instance's (refused)
    strands = hybrid_strands(scene, source, workdir=workdir)
    layered = [(shape, coat) for shape, coat in pairs if coat.wants_layer]
    shells = [((shape.id() or 'shape') + '_shell', shell_shape(mi, shape, coat))
              for shape, coat in layered]
    if not shells and not strands:
        return scene
    # the layer's shadow rays pass its shells' null transmission
    integrator = volumetric(mi, scene.integrator()) if shells else scene.integrator()
    return rebuilt(scene, integrator, shells + strands)


def load_file(path: str, **defines: str) -> mi.Scene:
    """``mi.load_file`` followed by :func:`prepare`."""
    return prepare(mi.load_file(path, **defines),
                   source=lambda: mi.load_file(path, **defines))


def load_dict(scene_dict: Mapping[str, Any]) -> mi.Scene:
    """``mi.load_dict`` followed by :func:`prepare`."""
    return prepare(mi.load_dict(scene_dict), source=lambda: mi.load_dict(scene_dict))
