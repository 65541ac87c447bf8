"""The written scene: the fitted values in the scene's own XML, bitmaps beside it."""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from typing import Mapping, Optional

import numpy as np

from .. import xmlscene
from ..images import write_exr
from ..params import COLOR_PARAMS
from .problem import FitError
from .run import FitResult


def fitted_xml(result: FitResult, out_path: str,
               defines: Optional[Mapping[str, str]] = None) -> None:
    """Write the scene with the fitted values in place (bitmaps as EXRs beside it).

    The scene keeps its structure, comments and indentation. A fitted parameter whose
    element reads a ``<default>`` (``value="$density"``) keeps reading it, and the
    default takes the fitted value, so ``-D density=...`` still works on the fitted
    scene; one given literally is replaced in place. The ``defines`` the fit ran with
    update their defaults too.
    """
    if result.scene_path is None:
        raise FitError('the fit has no scene file to write into: fit an XML scene with fit()')
    tree = xmlscene.parse(result.scene_path)
    root = tree.getroot()
    base = os.path.dirname(os.path.abspath(result.scene_path))
    out_dir = os.path.dirname(os.path.abspath(out_path))
    defaults = {d.get('name'): d for d in root.iter('default')}
    for k, v in (defines or {}).items():
        if k in defaults:
            defaults[k].set('value', str(v))
    bsdfs = [b for b in root.iter('bsdf') if b.get('type') == 'fakefur']
    if len(bsdfs) != 1:
        raise FitError(f'the scene has {len(bsdfs)} fakefur BSDFs; writing the fit needs one')
    bsdf = bsdfs[0]
    for name, key in result.keys:
        value = result.values[key]
        node = next((c for c in bsdf if c.get('name') == name), None)
        if key.endswith('.data'):  # a bitmap's texels (a <texture>: resolve found it)
            assert node is not None
            fname = os.path.join(out_dir, f'fitted_{name}.exr')
            arr = np.asarray(value, np.float32)
            arr = arr if arr.ndim == 3 else arr[..., None]
            write_exr(fname, np.repeat(arr, 3, axis=2) if arr.shape[2] == 1 else arr,
                      {'fitted': name})
            for s in node.iter('string'):
                if s.get('name') == 'filename':
                    s.set('value', fname)
            continue
        flat = np.asarray(value, np.float64).ravel()
        if node is not None and node.tag in ('texture',):
            raise FitError(f'"{name}" is a texture without stored values; cannot write it')
        text = (', '.join(f'{c:.6g}' for c in flat) if name in COLOR_PARAMS and flat.size == 3
                else f'{flat[0]:.6g}')
        ref = re.fullmatch(r'\$(\w+)', (node.get('value') or '').strip()) if node is not None \
            else None
        if ref and ref.group(1) in defaults:
            defaults[ref.group(1)].set('value', text)
            continue
        tag = 'rgb' if name in COLOR_PARAMS and flat.size == 3 else 'float'
        el = ET.Element(tag, name=name, value=text)
        if node is not None:
            xmlscene.replace(bsdf, node, el)
        else:  # a parameter the scene left at its default: add it, indented as the rest
            xmlscene.append(bsdf, el)
    # relative paths in the original stay valid from the new location
    xmlscene.rebase_paths(root, base, out_dir)
    with open(out_path, 'w', encoding='utf-8') as f:
        f.write(xmlscene.to_text(root, xmlscene.head_of(result.scene_path, root.tag)))
