"""What the package's loaders grow, written out for Mitsuba's own: ``fakefur layer``.

Mitsuba's ``mi.load_file`` cannot add a shape or measure a mesh, so it cannot grow the
fur layer that a coat with ``shell`` asks for, the curvature of ``curved`` or the
strands of ``hybrid`` (the package's loaders do: fakefur_mi.load). ``fakefur layer
SCENE -o OUT.xml`` writes the scene as the package's loaders make it, in files that
``mi.load_file`` loads as they are (after ``import fakefur_mi``, which registers the
plugins):

- each furred mesh with a layer as a PLY in world space, with its attributes and the
  curvature that the loaders measured (``vertex_curvature``, ...), and its shell as a
  PLY beside it (its height per vertex, the spread S, the skin's attributes);
- the XML scene: the user's own (comments and layout kept, -D values as <default>s,
  file names made valid from the output's folder), with each such coat's ``shell`` and
  ``curved`` replaced by what they made (the curvature as mesh attributes or vectors),
  a ``fakefur_shell`` shape over each skin, and ``path`` / ``prb`` as ``volpath`` /
  ``prbvolpath`` (the layer's shadow rays need null transmission);
- a curved coat without the layer: its mesh as a PLY with the curvature;
- a coat with ``hybrid``: its density the ``fakefur_hybrid`` texture the loaders split
  it with (for the scene's camera), and its strands as a ``linearcurve`` file and a
  ``.npy`` of their directions beside the scene, shaded by ``fakefur_strand``.

All files are written whole or not at all (fakefur_mi.images.atomic_outputs).
"""

from __future__ import annotations

import copy
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from typing import Any, Mapping, Optional, TYPE_CHECKING
from types import ModuleType

import numpy as np

from . import xmlscene
from .curvature import DIAGONAL, DIVERGENCE, SHEAR, constant_curvature
from .hybrid import STRAND_PARAMS, strand_normalization
from .load import prepare
from .shells import SPREAD, SWAP_TYPES
from .params import FakeFurError, is_coat, shape_name
from .scene import SceneError, mitsuba_message, scene_tree

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


def _element(tag: str, **attrs: object) -> ET.Element:
    return ET.Element(tag, {k: str(v) for k, v in attrs.items()})


def _attribute_texture(name: str, attribute: str) -> ET.Element:
    tex = _element('texture', type='mesh_attribute', name=name)
    tex.append(_element('string', name='name', value=attribute))
    return tex


def _ply_shape(ident: Optional[str], filename: str, name: Optional[str] = None) -> ET.Element:
    el = _element('shape', type='ply', **({'id': ident} if ident else {}),
                  **({'name': name} if name else {}))
    el.append(_element('string', name='filename', value=filename))
    return el


def _skin_as_ply(skin_el: ET.Element, filename: str) -> None:
    """The skin's element made a world-space PLY: its objects (BSDF, emitter, media)
    and face_normals kept, the loader's other properties (the transform) dropped."""
    keep = [k for k in skin_el if not isinstance(k.tag, str) or k.tag in xmlscene.OBJECT_TAGS
            or k.tag == 'ref' or (k.get('name') == 'face_normals')]
    for k in list(skin_el):
        skin_el.remove(k)
    skin_el.set('type', 'ply')
    skin_el.text = None
    for k in [_element('string', name='filename', value=filename)] + keep:
        k.tail = None
        skin_el.append(k)
    ET.indent(skin_el, space='    ', level=1)


def _coat_as_written(mi: ModuleType, root: ET.Element, coat_el: ET.Element, shape: mi.Shape,
                     coat: mi.BSDF) -> None:
    """The coat's element without ``shell`` and ``curved``: the curvature that the
    loaders gave it written as mesh attributes (a mesh) or vectors (a sphere or a
    cylinder)."""
    for name in ('shell', 'curved'):
        xmlscene.remove_property(coat_el, name)
    if not coat.wants_curvature:
        return
    if shape.is_mesh():
        xmlscene.append(coat_el, _attribute_texture('curvature', DIAGONAL))
        xmlscene.append(coat_el, _attribute_texture('curvature_shear', SHEAR))
        if coat.has_divergence and not coat.divergence_given:
            xmlscene.append(coat_el, _attribute_texture('hair_divergence', DIVERGENCE))
    else:
        diag, shear = constant_curvature(mi, shape)
        for name, values in (('curvature', diag), ('curvature_shear', shear)):
            xmlscene.append(coat_el, _element('vector', name=name,
                                              value=xmlscene.numbers(values)))


def _shell_element(mi: ModuleType, skin: mi.Shape, skin_id: str, shell: mi.Shape,
                   coat_id: Optional[str], filename: str) -> ET.Element:
    """The fakefur_shell shape over ``skin``: a PLY (``filename``) over a mesh, the
    grown sphere or cylinder over one, with the layer's own copy inside its BSDF."""
    bsdf = _element('bsdf', type='fakefur_shell')
    bsdf.append(_element('ref', name='coat', id=coat_id))
    bsdf.append(_element('ref', name='skin', id=skin_id))
    if skin.is_mesh():
        el = _ply_shape(shell.id(), filename)
        bsdf.append(_ply_shape(None, filename, name='layer'))
        bsdf.append(_attribute_texture('spread', SPREAD))
    else:
        kind = shell.class_name().lower()
        matrix = np.array(mi.traverse(shell)['to_world'].matrix, np.float64).reshape(4, 4)
        el = _element('shape', type=kind, id=shell.id())
        el.append(xmlscene.matrix_element('to_world', matrix))
        layer = _element('shape', type=kind, name='layer')
        layer.append(xmlscene.matrix_element('to_world', matrix))
        bsdf.append(layer)
        # S as the loader gave it: k^2 over a sphere, k over a cylinder, k = (R + h) / R
        skin_m = np.array(mi.traverse(skin)['to_world'].matrix, np.float64).reshape(4, 4)
        k = float(np.linalg.norm(matrix[:3, 0]) / np.linalg.norm(skin_m[:3, 0]))
        spread = k * k if kind == 'sphere' else k
        bsdf.append(_element('float', name='spread', value=xmlscene.number(spread)))
    el.append(bsdf)
    return el


def _integrator(root: ET.Element) -> None:
    """``path`` and ``prb`` as ``volpath`` and ``prbvolpath`` (their properties are the
    same); a scene without an integrator gets ``volpath`` (Mitsuba's default is path)."""
    el = next((e for e in root if e.tag == 'integrator'), None)
    if el is None:
        xmlscene.insert_first(root, _element('integrator', type='volpath'))
    elif (kind := el.get('type')) in SWAP_TYPES:
        el.set('type', SWAP_TYPES[kind or ''])


def write_layer_scene(path: str, out: str,
                      defines: Optional[Mapping[str, str]] = None) -> list[str]:
    """Write ``path`` (XML or a Python scene script) with its fur layers grown as files
    that ``mi.load_file`` loads: ``out`` (an .xml) and PLYs beside it. Returns the paths
    written. Raises SceneError (one line) where it cannot."""
    import mitsuba as mi
    if not os.path.isfile(path):
        raise SceneError(f'scene file "{path}" does not exist')
    if os.path.splitext(out)[1].lower() != '.xml':
        raise SceneError(f'output "{out}" must end in .xml')
    root, head, defines = scene_tree(path, defines or {}, 'written by fakefur layer')
    base = os.path.dirname(os.path.abspath(path))
    xmlscene.name_objects(root)
    for shape_el in (e for e in root if e.tag == 'shape'):  # every coat under an id
        coat_el = xmlscene.child_object(root, shape_el, 'bsdf')
        if coat_el is not None and coat_el.get('type') == 'fakefur' and not coat_el.get('id'):
            coat_el.set('id', f'{shape_el.get("id")}_coat')
    loading = copy.deepcopy(root)  # file names made absolute: a string has no folder
    xmlscene.rebase_paths(loading, base, None)
    with tempfile.TemporaryDirectory(prefix='fakefur_layer_') as grown:
        try:
            scene = mi.load_string(xmlscene.to_text(loading, head), **defines)
            pairs = [(s, s.bsdf()) for s in scene.shapes() if is_coat(s.bsdf())
                     and (s.bsdf().wants_layer or s.bsdf().wants_curvature
                          or s.bsdf().wants_hybrid)]
            if not pairs:
                raise SceneError(f'"{path}" has no coat with "shell", "curved" or "hybrid": '
                                 'there is nothing that Mitsuba\'s own loaders leave out')
            scene = prepare(scene, workdir=grown)  # the hybrid's strands kept in grown
        except SceneError:
            raise
        except FakeFurError as e:
            raise SceneError(f'"{path}": {str(e).removeprefix("fakefur: ")}') from None
        except Exception as e:
            raise SceneError(f'cannot load "{path}": {mitsuba_message(e)}') from None
        return _write(mi, scene, pairs, root, head, path, out, base, defines, grown)


def _write(mi: ModuleType, scene: mi.Scene, pairs: list[tuple[mi.Shape, mi.BSDF]],
           root: ET.Element, head: str, path: str, out: str, base: str,
           defines: Mapping[str, str], grown: str) -> list[str]:
    """write_layer_scene's files, from the prepared ``scene``: the XML and beside it
    the PLYs (a skin with curvature or a shell, and its shell), the hybrid's strands
    (their curve file and directions, copied from ``grown``)."""
    from .images import ImageError, atomic_outputs
    out_dir = os.path.dirname(os.path.abspath(out))
    xmlscene.rebase_paths(root, base, out_dir)
    xmlscene.write_defines(root, defines)
    stem = os.path.splitext(os.path.basename(out))[0]
    shells = {s.id(): s for s in scene.shapes() if s.id().endswith('_shell')}
    writes: list[tuple[str, Any]] = []  # (path, mesh) of every PLY
    copies: list[tuple[str, str]] = []  # (path, the grown file it is a copy of)
    written = set()  # the coats written (one may be on several shapes)
    for skin, coat in pairs:
        skin_el = xmlscene.by_id(root, skin.id())
        coat_el = xmlscene.child_object(root, skin_el, 'bsdf') if skin_el is not None else None
        if skin_el is None or coat_el is None or not is_coat(coat):
            raise SceneError(f'"{path}": cannot find {shape_name(skin)} and its coat in the '
                             'scene\'s XML')
        if skin.is_mesh() and (coat.wants_layer or coat.wants_curvature):
            skin_file = f'{stem}_{skin.id()}.ply'  # with the curvature the loaders measured
            _skin_as_ply(skin_el, skin_file)
            writes.append((os.path.join(out_dir, skin_file), skin))
        if id(coat_el) not in written:
            written.add(id(coat_el))
            _coat_as_written(mi, root, coat_el, skin, coat)
        added = []
        if coat.wants_layer:
            shell = shells[skin.id() + '_shell']
            shell_file = f'{stem}_{skin.id()}_shell.ply'
            if skin.is_mesh():
                writes.append((os.path.join(out_dir, shell_file), shell))
            added.append(_shell_element(mi, skin, skin.id(), shell, coat_el.get('id'),
                                        shell_file))
        if coat.wants_hybrid:
            added += _hybrid_elements(coat, coat_el, skin.id() + '_strands', stem, grown,
                                      out_dir, copies)
        for new in reversed(added):
            new.tail = skin_el.tail
            root.insert(list(root).index(skin_el) + 1, new)
            ET.indent(new, space='    ', level=1)
    if any(coat.wants_layer for _, coat in pairs):
        _integrator(root)
    paths = [os.path.abspath(out)] + [p for p, _ in writes] + [p for p, _ in copies]
    try:
        with atomic_outputs(paths) as tmps:
            with open(tmps[0], 'w', encoding='utf-8') as fh:
                fh.write(xmlscene.to_text(root, head))
            for tmp, (_, mesh) in zip(tmps[1:], writes):
                mesh.write_ply(tmp)
            for tmp, (_, source) in zip(tmps[1 + len(writes):], copies):
                shutil.copyfile(source, tmp)
    except ImageError as e:
        raise SceneError(str(e)) from None
    return paths


def _hybrid_elements(coat: mi.BSDF, coat_el: ET.Element, name: str, stem: str, grown: str,
                     out_dir: str, copies: list[tuple[str, str]]) -> list[ET.Element]:
    """The hybrid of a coat written out: the coat's ``hybrid`` dropped and its density
    the ``fakefur_hybrid`` texture that the loaders split it with; a ``linearcurve`` of
    its strands (their files, in ``grown``, to be copied to ``out_dir``: added to
    ``copies``) with the coat's hair. None where the camera needs no strands."""
    xmlscene.remove_property(coat_el, 'hybrid')
    xmlscene.remove_property(coat_el, 'density')
    xmlscene.append(coat_el, xmlscene.object_element('density',
                                                     coat.texture('density').as_dict()))
    curve, tangents = (os.path.join(grown, f'{name}{end}')
                       for end in ('.txt', '_tangents.npy'))
    if not os.path.isfile(curve):
        return []
    files = [f'{stem}_{name}{end}' for end in ('.txt', '_tangents.npy')]
    copies += [(os.path.join(out_dir, files[0]), curve),
               (os.path.join(out_dir, files[1]), tangents)]
    shape = _element('shape', type='linearcurve', id=name)
    shape.append(_element('string', name='filename', value=files[0]))
    bsdf = _element('bsdf', type='fakefur_strand')
    bsdf.append(_element('string', name='tangents', value=files[1]))
    bsdf.append(_element('string', name='normalization',
                         value=strand_normalization(coat.multiple_scattering)))
    for k in coat_el:  # the coat's hair, as the user gave it (its $defaults too)
        if isinstance(k.tag, str) and k.get('name') in STRAND_PARAMS:
            bsdf.append(copy.deepcopy(k))
    shape.append(bsdf)
    return [shape]
