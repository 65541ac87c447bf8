"""Mitsuba XML scenes as editable trees: the fit's fitted scene and the viewer's
saved look are the user's scene with values changed in place.

A tree keeps the file's comments and indentation. Python scene scripts become
trees too (:func:`dict_to_tree`), so a look tuned on a dict scene is saved as an
XML scene that ``fakefur render`` loads. Values are written so that Mitsuba reads
back the same single-precision numbers (:func:`number`).
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from typing import Any, Mapping, Optional, Union

import numpy as np
from numpy.typing import ArrayLike

# the elements that are Mitsuba objects (an XML tag per plugin kind)
OBJECT_TAGS = ('integrator', 'sensor', 'film', 'sampler', 'rfilter', 'shape', 'bsdf',
               'texture', 'emitter', 'medium', 'phase', 'volume', 'spectrum')


class XMLSceneError(ValueError):
    """A scene cannot be turned into, or edited as, an XML tree."""


def parse(path: str) -> ET.ElementTree[ET.Element]:
    """The element tree of an XML file, its comments kept."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        return ET.parse(path, parser)
    except ET.ParseError as e:
        raise XMLSceneError(f'"{path}" is not well-formed XML: {e}') from None


def head_of(path: str, root_tag: str = 'scene') -> str:
    """What stands before the root element of an XML file (its declaration, a header
    comment), to write back as it was."""
    text = open(path, encoding='utf-8').read()
    i = text.find('<' + root_tag)
    return text[:i] if i >= 0 else ''


def to_text(root: ET.Element, head: str = '<?xml version="1.0" encoding="utf-8"?>\n') -> str:
    return head + ET.tostring(root, encoding='unicode').replace(' />', '/>') + '\n'


def replace(parent: ET.Element, old: ET.Element, new: ET.Element) -> None:
    """Put ``new`` where ``old`` was, with its indentation (tail)."""
    index = list(parent).index(old)
    new.tail = old.tail
    parent.remove(old)
    parent.insert(index, new)
    ws = (list(parent)[index - 1].tail if index else parent.text) or '\n'
    _indent_inside_at(new, ws)


def name_objects(root: ET.Element) -> None:
    """An id on every top-level object of a scene's tree that has none (``shape0``, ...),
    so that the loaded objects' ids (and traverse's keys) name the tree's elements."""
    taken = {e.get('id') for e in root.iter() if e.get('id')}
    counts: dict[str, int] = {}
    for el in root:
        if el.tag in OBJECT_TAGS and not el.get('id'):
            while True:
                counts[el.tag] = counts.get(el.tag, -1) + 1
                ident = f'{el.tag}{counts[el.tag]}'
                if ident not in taken:
                    break
            el.set('id', ident)
            taken.add(ident)


def write_defines(root: ET.Element, defines: Mapping[str, str]) -> None:
    """``defines`` (name -> value, as -D gives them) as the scene's own <default>s, a new
    one where the scene has none, so that the scene renders the same without them."""
    for name, value in defines.items():
        el = next((e for e in root if e.tag == 'default' and e.get('name') == name), None)
        if el is None:
            el = ET.Element('default', name=name)
            insert_first(root, el)
        el.set('value', str(value))


def insert_first(parent: ET.Element, el: ET.Element) -> None:
    """Insert ``el`` as the first child of ``parent``, indented as the first one was."""
    el.tail = parent.text if parent.text and not parent.text.strip() else '\n'
    parent.insert(0, el)


def append(parent: ET.Element, el: ET.Element) -> None:
    """Add ``el`` as the last child of ``parent``, indented as its other children."""
    kids = list(parent)
    if kids:
        el.tail = kids[-1].tail
        kids[-1].tail = kids[-2].tail if len(kids) > 1 else parent.text
    else:
        parent.text = (parent.tail or '\n') + '    '
        el.tail = parent.tail or '\n'
    parent.append(el)
    kids = list(parent)
    _indent_inside_at(el, (kids[-2].tail if len(kids) > 1 else parent.text) or '\n')


def _indent_inside_at(el: ET.Element, before: str) -> None:
    """Indent a new element's children one step in from its own indentation, the
    whitespace ``before`` it."""
    if len(el) and el.text is None:
        ws = before.rsplit('\n', 1)[-1]
        ET.indent(el, space='    ', level=len(ws) // 4)


def rebase_paths(root: ET.Element, base: str, out_dir: Optional[str] = None) -> None:
    """Make the relative file names of a scene found from ``base`` (its folder) valid
    from ``out_dir`` (relative to it), or absolute where ``out_dir`` is None."""
    def moved(p: str) -> str:
        if os.path.isabs(p) or p.startswith('$'):
            return p
        full = os.path.normpath(os.path.join(base, p))
        return full if out_dir is None else os.path.relpath(full, out_dir)
    for s in root.iter('string'):
        if s.get('name') == 'filename' and (value := s.get('value')):
            s.set('value', moved(value))
    for inc in root.iter('include'):
        if filename := inc.get('filename'):
            inc.set('filename', moved(filename))
    for p in root.iter('path'):
        if value := p.get('value'):
            p.set('value', moved(value))


def number(x: Union[float, np.floating]) -> str:
    """A float as the shortest text that reads back as the same single-precision value
    (Mitsuba parses a double and rounds it to float)."""
    x = np.float32(x)
    if x == 0 or 1e-4 <= abs(x) < 1e7:
        return np.format_float_positional(x, unique=True, precision=None, trim='-')
    return np.format_float_scientific(x, unique=True, precision=None, trim='-')


def numbers(values: ArrayLike) -> str:
    return ', '.join(number(v) for v in np.asarray(values, np.float64).ravel())


def matrix_element(name: str, matrix: ArrayLike) -> ET.Element:
    """``<transform name=...><matrix value="16 numbers"/></transform>``."""
    t = ET.Element('transform', name=name)
    ET.SubElement(t, 'matrix', value=' '.join(number(v) for v in
                                              np.asarray(matrix, np.float64).ravel()))
    return t


# -- dict scenes -> trees ----------------------------------------------------------

def _object_tag(plugin: str) -> str:
    import mitsuba as mi
    kind = str(mi.PluginManager.instance().plugin_type(plugin)).rsplit('.', 1)[-1]
    tags = {'Shape': 'shape', 'BSDF': 'bsdf', 'Emitter': 'emitter', 'Sensor': 'sensor',
            'Film': 'film', 'Sampler': 'sampler', 'ReconstructionFilter': 'rfilter',
            'Texture': 'texture', 'Integrator': 'integrator', 'Medium': 'medium',
            'PhaseFunction': 'phase', 'Volume': 'volume'}
    if kind in tags:
        return tags[kind]
    from .registry import PLUGINS, TEXTURES
    if plugin in PLUGINS:  # Python plugins report no kind: this package's BSDFs
        return 'bsdf'
    if plugin in TEXTURES:  # and its textures
        return 'texture'
    raise XMLSceneError(f'cannot write a "{plugin}" object as XML (unknown plugin kind)')


def _value_element(name: str, value: Any) -> ET.Element:
    import mitsuba as mi
    if isinstance(value, dict):
        kind = value.get('type')
        if kind == 'rgb':
            return ET.Element('rgb', name=name, value=numbers(value['value']))
        if kind == 'spectrum' and not isinstance(value.get('value'), (list, tuple)):
            return ET.Element('spectrum', name=name, value=number(value['value']))
        if kind is None:
            raise XMLSceneError(f'"{name}": a nested dict needs a "type"')
        if kind == 'ref':  # another object of the scene, by its id
            return ET.Element('ref', name=name, id=value['id'])
        return object_element(name, value)
    if isinstance(value, bool):
        return ET.Element('boolean', name=name, value='true' if value else 'false')
    if isinstance(value, (int, np.integer)):
        return ET.Element('integer', name=name, value=str(int(value)))
    if isinstance(value, (float, np.floating)):
        return ET.Element('float', name=name, value=number(value))
    if isinstance(value, str):
        return ET.Element('string', name=name, value=value)
    if isinstance(value, (mi.ScalarTransform4f, mi.ScalarTransform4d)):
        return matrix_element(name, np.array(value.matrix, np.float64))
    if isinstance(value, (list, tuple)) or type(value).__name__.startswith('Scalar'):
        comps = [float(c) for c in value]
        if len(comps) == 3:
            return ET.Element('vector', name=name, value=numbers(comps))
    raise XMLSceneError(f'cannot write "{name}" = {value!r} as XML')


def object_element(name: Optional[str], spec: Mapping[str, Any],
                    ident: Optional[str] = None) -> ET.Element:
    el = ET.Element(_object_tag(spec['type']), type=spec['type'])
    if ident is not None:
        el.set('id', ident)
    elif name is not None:
        el.set('name', name)
    for k, v in spec.items():
        if k == 'type':
            continue
        if k == 'id':
            el.set('id', v)
            continue
        el.append(_value_element(k, v))
    return el


def indent(root: ET.Element) -> None:
    ET.indent(root, space='    ')


def dict_to_tree(scene: Mapping[str, Any]) -> ET.Element:
    """The XML tree of a dict scene (``mi.load_dict``'s format): top-level keys become
    ids, as load_dict makes them."""
    if scene.get('type') != 'scene':
        raise XMLSceneError('a dict scene must have "type": "scene"')
    root = ET.Element('scene', version='3.0.0')
    for k, v in scene.items():
        if k == 'type':
            continue
        if not (isinstance(v, dict) and 'type' in v):
            raise XMLSceneError(f'scene entry "{k}" is not an object')
        root.append(object_element(None, v, ident=k))
    indent(root)
    return root


# -- finding what a traverse key names ---------------------------------------------

def by_id(root: ET.Element, ident: Optional[str]) -> Optional[ET.Element]:
    return next((e for e in root.iter() if e.get('id') == ident), None)


def child_object(root: ET.Element, el: ET.Element, name: str) -> Optional[ET.Element]:
    """The object child of ``el`` that traverse calls ``name`` (a ``<ref>`` followed)."""
    kids = [k for k in el if isinstance(k.tag, str)]
    hit = next((k for k in kids if k.get('name') == name and
                (k.tag in OBJECT_TAGS or k.tag == 'ref')), None)
    if hit is None:
        hit = next((k for k in kids if k.tag == name), None)
    if hit is None:  # a <ref id=".."/> to an object of that kind
        hit = next((k for k in kids if k.tag == 'ref'
                    and (target := by_id(root, k.get('id'))) is not None
                    and target.tag == name), None)
    if hit is not None and hit.tag == 'ref':
        hit = by_id(root, hit.get('id'))
    return hit


def object_at(root: ET.Element, path: str) -> Optional[ET.Element]:
    """The element of the object that a traverse key's leading part names
    (``dog.bsdf`` -> the ``<bsdf>`` of the shape with id ``dog``), or None."""
    parts = path.split('.')
    el = by_id(root, parts[0])
    for p in parts[1:]:
        if el is None:
            return None
        el = child_object(root, el, p)
    return el


def property_of(el: ET.Element, name: Optional[str]) -> Optional[ET.Element]:
    return next((k for k in el if isinstance(k.tag, str) and k.get('name') == name), None)


def set_property(root: ET.Element, el: ET.Element, new: ET.Element) -> None:
    """Replace (or add) the property of ``el`` that ``new`` names. Where the old value
    reads a ``<default>`` (``value="$x"``) of the same kind, the default takes the new
    value instead, so that ``-D x=...`` keeps working on the written scene."""
    old = property_of(el, new.get('name'))
    if old is not None and old.tag == new.tag and new.get('value') is not None:
        m = re.fullmatch(r'\$(\w+)', (old.get('value') or '').strip())
        default = next((d for d in root.iter('default') if m and d.get('name') == m.group(1)),
                       None)
        if default is not None:
            default.set('value', new.get('value') or '')
            return
    if old is not None:
        replace(el, old, new)
    else:
        append(el, new)


def remove_property(el: ET.Element, name: str) -> None:
    """Remove the property of ``el`` named ``name``, if it has one; the last child's
    tail (the indentation of the closing tag) goes to the child before it."""
    old = property_of(el, name)
    if old is None:
        return
    kids = list(el)
    at = kids.index(old)
    if at == len(kids) - 1:
        if at > 0:
            kids[at - 1].tail = old.tail
        else:
            el.text = old.tail
    el.remove(old)
