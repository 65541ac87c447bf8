"""The state behind ``fakefur view``: a scene, its controls, a camera, and the
progressive image, without any web code (``fakefur_mi.webview`` serves it).

:class:`View` loads a scene (XML or Python scene script) as an XML tree with an
id on every top-level object, so that each control knows both its
``mi.traverse`` key (changed with ``params.update()``, no kernel compiled) and
the element it edits when the look is saved. A saved look is the user's scene
with the changed values in place: ``fakefur render`` renders it exactly as the
viewer's scene renders.

Frames are rendered by a frozen function (``dr.freeze``) in JIT variants: the first
frame traces the render and records its kernels, later frames replay them with the
parameters' current values, so a frame costs its kernels alone (the Python plugins
are not traced again; on Figure 4 with the fur layer, 320x160, a 1-spp frame took
0.25 s traced and 0.03 s frozen). What changes a kernel (a reload, the film's size)
starts a new frozen function; where Dr.Jit cannot freeze the render (a plugin outside
the scene alive in the process), frames are traced (:func:`frame_function`).

Everything that touches Mitsuba runs on one thread (the viewer's render thread);
:meth:`View.check` only reads the controls, so a server may call it anywhere.
All problems are :class:`ViewError` with one line naming the control, its range
and the value.
"""

from __future__ import annotations

import copy
import difflib
import gc
import math
import os
import re
import xml.etree.ElementTree as ET
from types import ModuleType
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional, Sequence

import numpy as np

from . import xmlscene
from .images import atomic_outputs, tonemap, write_exr, write_png
from .load import prepare
from .params import (COLOR_PARAMS, FLOAT_PARAMS, LAYER_HEIGHT_PARAMS, TANGENT_SPACES,
                     DEFAULT_TANGENT_SPACE, FakeFurError,
                     check_hair_count, check_range, is_coat, srgb8_to_linear)
from .scene import (SceneError, check_film_memory, mitsuba_message,
                    orbit_target, scene_tree, set_resolution)

if TYPE_CHECKING:  # annotations only: mitsuba is imported where it is used
    import mitsuba as mi


# a control's value as the page sends it (a number, a bool, a string, three numbers), and
# what a control does with one: check (and normalise) it, push it into the scene's
# parameters, write it into the scene's XML tree
Value = Any
Check = Callable[[Value], Value]
Push = Callable[[Value], None]
Write = Callable[[ET.Element, Value], None]


class ViewError(ValueError):
    """A control got a value it cannot take, or the view cannot do what was asked."""


# What the sliders span (the model's ranges, params.py, are what is checked; these
# are only the slider ends; log: a logarithmic slider).
SLIDER = {
    'exponent': ('log', 0.5, 1000.0), 'density': ('log', 0.01, 1000.0),
    'hair_area': ('log', 0.001, 10.0), 'length': ('log', 0.01, 100.0),
    'radius_base': ('log', 1e-4, 1.0), 'radius_tip': ('log', 1e-4, 1.0),
    'surface_cos_min': ('linear', -1.0, 1.0), 'surface_cos_max': ('linear', -1.0, 1.0),
    'lift': ('linear', 0.0, 90.0), 'spread': ('linear', 0.0, 30.0),
}
LOG_REACH = 100.0        # a log slider reaches this factor either side of the scene's value
MAX_SIDE = 2048          # a film side the viewer takes at most (4 Mpixel: ~2 s a frame)
MAX_SPP = 65536
MAX_HAIR_COUNT = 1000    # the slider's end (any count >= 1 is accepted)


def _number(name: str, v: Value) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ViewError(f'"{name}" must be a number, got {v!r}')
    v = float(v)
    if not math.isfinite(v):
        raise ViewError(f'"{name}" must be finite, got {v}')
    return v


def _whole(name: str, v: Value, lo: int, hi: int) -> int:
    v = _number(name, v)
    if v != int(v) or not lo <= v <= hi:
        raise ViewError(f'"{name}" must be a whole number in [{lo}, {hi}], got {v:g}')
    return int(v)


def _fakefur_check(fn: Callable[..., None], *args: Any) -> None:
    try:
        fn(*args)
    except FakeFurError as e:
        raise ViewError(str(e).removeprefix('fakefur: ')) from None


def hex_to_linear(text: str) -> list[float]:
    r, g, b = (int(text[i:i + 2], 16) for i in (1, 3, 5))
    return list(srgb8_to_linear(r, g, b))


def linear_to_hex(rgb: Sequence[float]) -> str:
    c = tonemap(np.asarray(rgb, np.float64).reshape(1, 1, 3))[0, 0]
    return '#' + ''.join(f'{int(x):02x}' for x in c)


def f32(x: float) -> float:
    return float(np.float32(x))


class Control:
    """One control of the page: what it shows (``spec``), how a value is checked,
    pushed into the scene's parameters and written into the XML tree."""

    def __init__(self, cid: str, label: str, group: str, kind: str, value: Value,
                 lo: Optional[float] = None, hi: Optional[float] = None, *, check: Check,
                 write: Write, doc: str = '', options: Optional[Sequence[str]] = None,
                 push: Optional[Push] = None, reload: bool = False) -> None:
        self.id, self.label, self.group, self.kind = cid, label, group, kind
        self.value, self.lo, self.hi, self.doc, self.options = value, lo, hi, doc, options
        self.check, self.push, self.write, self.reload = check, push, write, reload

    def spec(self) -> dict[str, Any]:
        s = {'id': self.id, 'label': self.label, 'group': self.group, 'kind': self.kind,
             'value': self.value, 'doc': self.doc, 'reload': self.reload}
        if self.lo is not None:
            s.update(min=self.lo, max=self.hi)
        if self.options:
            s['options'] = list(self.options)
        return s


class View:
    """A scene to look at and tune: controls, camera, progressive image."""

    def __init__(self, path: str, defines: Optional[Mapping[str, str]] = None,
                 res: tuple[int, int] = (320, 160), spp: int = 64) -> None:
        import mitsuba as mi
        self.mi = mi
        self.path = path
        self.stem = os.path.splitext(os.path.basename(path))[0]
        self.base = os.path.dirname(os.path.abspath(path))
        if not os.path.isfile(path):
            raise SceneError(f'scene file "{path}" does not exist')
        self.tree, self.head, self.defines = scene_tree(path, defines or {},
                                                        'saved by fakefur view')
        xmlscene.name_objects(self.tree)
        self.values: dict[str, Value] = {}  # control id -> value the user set
        self.camera_to_world: Optional[np.ndarray] = None  # set once the camera moves
        self.res = (int(res[0]), int(res[1]))
        self.spp_target = spp
        self._load(self.look_tree())
        self.reset()

    # -- the scene as a tree ---------------------------------------------------

    def look_tree(self, out_dir: Optional[str] = None) -> ET.Element:
        """A copy of the scene's tree with every changed value in place; relative file
        names made valid from ``out_dir`` (absolute where it is None)."""
        root = copy.deepcopy(self.tree)  # its comments too (a text round trip drops them)
        xmlscene.write_defines(root, self.defines)
        for cid, value in self.values.items():
            self.controls[cid].write(root, value)
        sensor = self._sensor_element(root)
        if self.camera_to_world is not None:
            xmlscene.set_property(root, sensor, xmlscene.matrix_element(
                'to_world', self.camera_to_world))
        film = xmlscene.child_object(root, sensor, 'film')
        sampler = xmlscene.child_object(root, sensor, 'sampler')
        if film is None or sampler is None:
            raise ViewError('the scene\'s sensor needs a <film> and a <sampler> to be saved')
        for name, v in (('width', self.res[0]), ('height', self.res[1])):
            xmlscene.set_property(root, film, ET.Element('integer', name=name, value=str(v)))
        for name in ('crop_offset_x', 'crop_offset_y', 'crop_width', 'crop_height'):
            xmlscene.remove_property(film, name)
        xmlscene.set_property(root, sampler, ET.Element('integer', name='sample_count',
                                                        value=str(self.spp_target)))
        xmlscene.rebase_paths(root, self.base, out_dir)
        return root

    def _sensor_element(self, root: ET.Element) -> ET.Element:
        el = xmlscene.by_id(root, self.sensor_id) if hasattr(self, 'sensor_id') else None
        return el if el is not None else next(e for e in root if e.tag == 'sensor')

    def _load(self, root: ET.Element) -> None:
        mi = self.mi
        text = xmlscene.to_text(root, self.head)
        try:
            scene = mi.load_string(text, **self.defines)
        except Exception as e:
            raise ViewError(f'cannot load "{self.path}": {mitsuba_message(e)}') from None
        try:  # checked, and the layer grown (its height follows the length at load)
            scene = prepare(scene)
        except FakeFurError as e:
            raise ViewError(f'"{self.path}": {str(e).removeprefix("fakefur: ")}') from None
        if not scene.sensors():
            raise ViewError(f'scene "{self.path}" has no sensor to render from')
        check_film_memory(*self.res)
        set_resolution(scene, self.res)
        self.scene = scene
        self._frozen: Optional[Frames] = None  # the frozen render: a new scene records anew
        # a scene replaced by a reload may sit in reference cycles: freed now, so that
        # the next recording finds no object that the new scene does not hold
        gc.collect()
        self.params = mi.traverse(scene)
        self.sensor_id = scene.sensors()[0].id()
        self._build_controls()
        self._init_camera()

    # -- controls ----------------------------------------------------------------

    def _build_controls(self) -> None:
        p = self.params
        keys = list(p.keys())
        self.controls: dict[str, Control] = {}
        for prefix in [k[:-len('.hair_count')] for k in keys if k.endswith('.hair_count')]:
            self._fakefur_controls(prefix)
        for emitter in self.scene.emitters():
            self._light_controls(emitter.id())
        self._render_controls()
        # what the user set stays set (a reload rebuilds the controls)
        for cid, v in self.values.items():
            if cid in self.controls:
                self.controls[cid].value = self._shown(self.controls[cid], v)

    def _shown(self, control: Control, v: Value) -> Value:
        return linear_to_hex(v) if control.kind == 'color' else v

    def _add(self, control: Control) -> None:
        self.controls[control.id] = control

    def _fakefur_controls(self, prefix: str) -> None:
        mi, p = self.mi, self.params
        group = f'{prefix} (fakefur)'
        root = self.tree
        # the coat (the object that holds hair_count): where it has a fur layer, the
        # parameters that set the layer's height reload the scene, which grows it anew
        coat = p.properties[f'{prefix}.hair_count'][2]
        regrow = is_coat(coat) and coat.layer_grown

        def write_prop(el_factory: Callable[[Value], ET.Element]) -> Write:
            def write(tree: ET.Element, v: Value) -> None:
                el = xmlscene.object_at(tree, prefix)
                if el is None:
                    raise ViewError(f'cannot find "{prefix}" in the scene to save it')
                xmlscene.set_property(tree, el, el_factory(v))
            return write

        for name, (_, doc) in COLOR_PARAMS.items():
            key = f'{prefix}.{name}.value'
            if key not in p:
                continue
            value = p[key]
            if isinstance(value, mi.Color3f):
                lin = [float(c[0]) for c in value]

                def check(v: Value, name: str = name) -> list[float]:
                    if isinstance(v, str) and re.fullmatch(r'#[0-9a-fA-F]{6}', v):
                        return [f32(c) for c in hex_to_linear(v)]
                    if not (isinstance(v, list) and len(v) == 3):
                        raise ViewError(f'"{name}" must be a colour "#rrggbb" or three '
                                        f'numbers, got {v!r}')
                    c = [_number(name, x) for x in v]
                    if min(c) < 0:
                        raise ViewError(f'"{name}" must be >= 0, got {min(c):g}')
                    return [f32(x) for x in c]

                def push(v: Value, key: str = key) -> None:
                    p[key] = _opaque(mi.Color3f(*v))

                def rgb(v: Value, name: str = name) -> ET.Element:
                    return ET.Element('rgb', name=name, value=xmlscene.numbers(v))

                write = write_prop(rgb)
                self._add(Control(f'{prefix}.{name}', name, group, 'color',
                                  linear_to_hex(lin), doc=doc, check=check, push=push,
                                  write=write))
            else:  # a grey spectrum: one number
                self._float_control(prefix, group, name, doc, float(value[0]), 'linear',
                                    0.0, 1.0, (0.0, None), write_prop)
        for name, par in FLOAT_PARAMS.items():
            key = f'{prefix}.{name}.value'
            if key not in p:
                continue
            kind, lo, hi = SLIDER.get(name, ('linear', 0.0, 1.0))
            v = float(p[key][0])
            if kind == 'linear':
                lo, hi = min(lo, v), max(hi, v)
            elif v > 0:  # a log slider: LOG_REACH either side of the scene's value at least
                lo, hi = min(lo, v / LOG_REACH), max(hi, v * LOG_REACH)
            lo = lo if par.lo is None else max(lo, par.lo)
            hi = hi if par.hi is None else min(hi, par.hi)
            self._float_control(prefix, group, name, par.doc, v, kind, lo, hi,
                                (par.lo, par.hi), write_prop,
                                reload=regrow and name in LAYER_HEIGHT_PARAMS)

        # hair_count: a plain value (0: the n -> infinity limit)
        hkey = f'{prefix}.hair_count'
        n = float(p[hkey][0])

        def check_count(v: Value) -> float:
            v = _number('hair_count', v)
            _fakefur_check(check_hair_count, v)
            return v

        def push_count(v: Value) -> None:
            p[hkey] = _opaque(mi.Float(v))

        self._add(Control(f'{prefix}.hair_count', 'hair_count', group, 'int', n, 0,
                          max(MAX_HAIR_COUNT, n), doc='n, hairs a ray meets at most '
                          '(0: the limit n -> infinity)', check=check_count, push=push_count,
                          write=write_prop(lambda v: ET.Element(
                              'integer' if v == int(v) else 'float', name='hair_count',
                              value=str(int(v)) if v == int(v) else xmlscene.number(v)))))

        tkey = f'{prefix}.tangent'
        if tkey in p and isinstance(p[tkey], mi.Vector3f):
            t = [float(c[0]) for c in p[tkey]]

            def check_tangent(v: Value) -> list[float]:
                if not (isinstance(v, list) and len(v) == 3):
                    raise ViewError(f'"tangent" must be three numbers, got {v!r}')
                c = [_number('tangent', x) for x in v]
                if max(abs(x) for x in c) == 0:
                    raise ViewError('"tangent" must not be (0, 0, 0)')
                return [f32(x) for x in c]

            def push_tangent(v: Value) -> None:
                p[tkey] = _opaque(mi.Vector3f(*v))

            self._add(Control(f'{prefix}.tangent', 'tangent', group, 'vector', t, -1.0, 1.0,
                              doc='T, the hair direction', check=check_tangent,
                              push=push_tangent, write=write_prop(lambda v: ET.Element(
                                  'vector', name='tangent', value=xmlscene.numbers(v))),
                              reload=regrow))

        # the switches that change the kernel or the scene: applied by reloading it
        el = xmlscene.object_at(root, prefix)
        ts = xmlscene.property_of(el, 'tangent_space') if el is not None else None
        ts_value = ts.get('value') if ts is not None else DEFAULT_TANGENT_SPACE

        def check_space(v: Value) -> str:
            if v not in TANGENT_SPACES:
                raise ViewError(f'"tangent_space" must be one of {", ".join(TANGENT_SPACES)}'
                                f', got {v!r}')
            return v

        switches = {'multiple_scattering': 'the energy-conserving multiple scattering (a '
                    'new kernel: compiled the first time)'}
        if is_coat(coat) and coat.has_hair_geometry and not coat.wants_layer:
            # the hybrid grows strands of the coat's length and radii; not with the layer
            switches['hybrid'] = ('strands where the camera resolves hairs or sees the '
                                  'outline, grown anew when the camera moves')
        for name, doc in switches.items():
            self._switch(prefix, group, coat, name, doc, write_prop)
        self._add(Control(f'{prefix}.tangent_space', 'tangent_space', group, 'choice',
                          ts_value, options=TANGENT_SPACES, doc='how "tangent" is read '
                          '(a new kernel)', check=check_space, write=write_prop(
                              lambda v: ET.Element('string', name='tangent_space', value=v)),
                          reload=True))

    def _switch(self, prefix: str, group: str, coat: mi.BSDF, name: str, doc: str,
                write_prop: Callable[[Callable[[Value], ET.Element]], Write]) -> None:
        """A boolean property of the coat, applied by reloading the scene; shown as the
        loaded coat has it (a ``$name`` default resolved)."""
        value = bool(coat.multiple_scattering if name == 'multiple_scattering'
                     else coat.wants_hybrid)

        def check(v: Value) -> bool:
            if not isinstance(v, bool):
                raise ViewError(f'"{name}" must be true or false, got {v!r}')
            return v

        self._add(Control(f'{prefix}.{name}', name, group, 'bool', value, doc=doc,
                          check=check, write=write_prop(lambda v: ET.Element(
                              'boolean', name=name, value='true' if v else 'false')),
                          reload=True))

    def _float_control(self, prefix: str, group: str, name: str, doc: str, v: float,
                       kind: str, lo: float, hi: float,
                       bounds: tuple[Optional[float], Optional[float]],
                       write_prop: Callable[[Callable[[Value], ET.Element]], Write],
                       reload: bool = False) -> None:
        mi, p = self.mi, self.params
        key = f'{prefix}.{name}.value'
        cid = f'{prefix}.{name}'

        def check(value: Value) -> float:
            value = _number(name, value)
            _fakefur_check(check_range, name, bounds[0], bounds[1], value, value)
            if name in ('surface_cos_min', 'surface_cos_max'):
                other = 'surface_cos_max' if name == 'surface_cos_min' else 'surface_cos_min'
                o = self.controls.get(f'{prefix}.{other}')
                if o is not None:
                    a, b = (value, o.value) if name == 'surface_cos_min' else (o.value, value)
                    if a > b:
                        raise ViewError(f'"surface_cos_min" ({a:g}) must be <= '
                                        f'"surface_cos_max" ({b:g})')
            return f32(value)

        def push(value: Value) -> None:
            p[key] = _opaque(mi.Float(value))

        self._add(Control(cid, name, group, kind, v, lo, hi, doc=doc, check=check, push=push,
                          write=write_prop(lambda value: ET.Element(
                              'float', name=name, value=xmlscene.number(value))),
                          reload=reload))

    def _light_controls(self, ident: str) -> None:
        mi, p = self.mi, self.params
        if not ident:
            return
        group = f'light {ident}'
        for prop in ('irradiance', 'radiance', 'intensity'):
            key = f'{ident}.{prop}.value'
            if key in p and isinstance(p[key], mi.Color3f):
                base = np.array([float(c[0]) for c in p[key]])
                strength = float(base.max())
                chroma = base / strength if strength > 0 else np.ones(3)

                def check(v: Value, prop: str = prop) -> float:
                    v = _number('strength', v)
                    if v < 0:
                        raise ViewError(f'"strength" of light "{ident}" must be >= 0, '
                                        f'got {v:g}')
                    return f32(v)

                def push(v: Value, key: str = key, chroma: np.ndarray = chroma) -> None:
                    p[key] = _opaque(mi.Color3f(*[f32(c * v) for c in chroma]))

                def write(tree: ET.Element, v: Value, prop: str = prop,
                          chroma: np.ndarray = chroma) -> None:
                    el = xmlscene.by_id(tree, ident)
                    if el is None:
                        raise ViewError(f'cannot find light "{ident}" in the scene to save it')
                    xmlscene.set_property(tree, el, ET.Element(
                        'rgb', name=prop, value=xmlscene.numbers([f32(c * v) for c in chroma])))

                self._add(Control(f'{ident}.strength', 'strength', group, 'log', strength,
                                  min(strength, 1e-3) if strength > 0 else 1e-3,
                                  max(100.0, 10 * strength), doc=f'{prop} (its largest '
                                  'channel; the colour kept)', check=check, push=push,
                                  write=write))
                break
        el = xmlscene.by_id(self.tree, ident)
        if el is None or el.get('type') != 'directional' or f'{ident}.to_world' not in p:
            return
        m = np.array(p[f'{ident}.to_world'].matrix, np.float64).reshape(4, 4)
        towards = -m[:3, 2] / np.linalg.norm(m[:3, 2])
        azimuth = math.degrees(math.atan2(towards[0], towards[2]))
        elevation = math.degrees(math.asin(max(-1.0, min(1.0, towards[1]))))

        def angle(label: str, lo: float, hi: float) -> Check:
            def check(v: Value) -> float:
                v = _number(label, v)
                if not lo <= v <= hi:
                    raise ViewError(f'"{label}" of light "{ident}" must be in [{lo}, {hi}] '
                                    f'degrees, got {v:g}')
                return v
            return check

        def push_direction(_v: Value) -> None:
            p[f'{ident}.to_world'] = self._light_transform(ident)

        def write_direction(tree: ET.Element, _v: Value) -> None:
            el = xmlscene.by_id(tree, ident)
            if el is None:
                raise ViewError(f'cannot find light "{ident}" in the scene to save it')
            xmlscene.remove_property(el, 'direction')
            xmlscene.set_property(tree, el, xmlscene.matrix_element(
                'to_world', np.array(self._light_transform(ident).matrix, np.float64)))

        for label, v, lo, hi in (('azimuth', azimuth, -180.0, 180.0),
                                 ('elevation', elevation, -90.0, 90.0)):
            self._add(Control(f'{ident}.{label}', label, group, 'linear', round(v, 3), lo, hi,
                              doc=f'{label} of the direction the light comes from, degrees',
                              check=angle(label, lo, hi), push=push_direction,
                              write=write_direction))

    def _light_transform(self, ident: str) -> mi.ScalarTransform4f:
        az = math.radians(self.controls[f'{ident}.azimuth'].value)
        el = math.radians(self.controls[f'{ident}.elevation'].value)
        towards = np.array([math.cos(el) * math.sin(az), math.sin(el),
                            math.cos(el) * math.cos(az)])
        d = -towards
        up = [0.0, 1.0, 0.0] if abs(d[1]) < 0.999 else [1.0, 0.0, 0.0]
        return self.mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[float(c) for c in d],
                                                   up=up)

    def _render_controls(self) -> None:
        group = 'render'

        def side(label: str) -> Check:
            return lambda v: _whole(label, v, 16, MAX_SIDE)

        self._add(Control('render.spp', 'spp', group, 'int', self.spp_target, 1, 4096,
                          doc='samples per pixel to accumulate (and of the saved scene)',
                          check=lambda v: _whole('spp', v, 1, MAX_SPP),
                          write=lambda tree, v: None))
        self._add(Control('render.width', 'width', group, 'int', self.res[0], 16, 1920,
                          doc='film width, pixels', check=side('width'),
                          write=lambda tree, v: None))
        self._add(Control('render.height', 'height', group, 'int', self.res[1], 16, 1080,
                          doc='film height, pixels', check=side('height'),
                          write=lambda tree, v: None))

    def specs(self) -> list[dict[str, Any]]:
        return [c.spec() for c in self.controls.values()]

    def check(self, values: Mapping[str, Value]) -> dict[str, Value]:
        """``values`` (control id -> value) checked and normalised; ViewError names the
        first bad one. Nothing is changed."""
        if not isinstance(values, dict) or not values:
            raise ViewError('expected values as {"control id": value, ...}')
        out = {}
        for cid, v in values.items():
            control = self.controls.get(cid)
            if control is None:
                close = difflib.get_close_matches(str(cid), list(self.controls), n=1)
                raise ViewError(f'unknown control "{cid}"' +
                                (f' (did you mean "{close[0]}"?)' if close else ''))
            out[cid] = control.check(v)
        w = out.get('render.width', self.res[0])
        h = out.get('render.height', self.res[1])
        if (w, h) != self.res:
            try:
                check_film_memory(w, h)
            except SceneError as e:
                raise ViewError(str(e).replace('(--res)', '(a smaller width and height)'))
        return out

    def set(self, values: Mapping[str, Value]) -> None:
        """Apply checked ``values``: parameters through ``params.update()`` (no new
        kernel), the two kernel switches and the resolution by reloading/resizing. On a
        failed reload nothing changes."""
        values = self.check(values)
        reload = any(self.controls[c].reload for c in values)
        if reload:
            old = dict(self.values)
            self.values.update({c: v for c, v in values.items() if not c.startswith('render.')})
            try:
                self._load(self.look_tree())
            except (ViewError, SceneError) as e:
                self.values = old
                raise ViewError(str(e)) from None
            values = {c: v for c, v in values.items() if c.startswith('render.')}
        for cid, v in values.items():
            control = self.controls[cid]
            control.value = self._shown(control, v)
            if cid == 'render.spp':
                self.spp_target = v
                continue
            if cid in ('render.width', 'render.height'):
                continue
            self.values[cid] = v
            if control.push is not None:  # a reload applied it (a switch's)
                control.push(v)
        res = (values.get('render.width', self.res[0]), values.get('render.height', self.res[1]))
        if res != self.res:
            self.res = res
            set_resolution(self.scene, res)
            self._frozen = None  # the film's size is in the kernels
            self.controls['render.width'].value, self.controls['render.height'].value = res
        if not reload:
            self.params.update()
        if self.camera_to_world is not None:
            self._push_camera()
        self.reset()

    # -- the camera -----------------------------------------------------------

    def _init_camera(self) -> None:
        key = f'{self.sensor_id}.to_world'
        m = np.array(self.params[key].matrix, np.float64).reshape(4, 4)
        if getattr(self, 'orbit', None) is not None:
            return  # a reload keeps where the camera is
        origin, target = orbit_target(self.scene)
        up = m[:3, 1] / np.linalg.norm(m[:3, 1])
        self.axis = np.array([0.0, 1.0, 0.0]) if abs(up[1]) > 0.5 else up
        self.orbit = {'target': np.array(target, np.float64),
                      'arm': np.array(origin, np.float64) - np.array(target, np.float64)}
        self.distance0 = float(np.linalg.norm(self.orbit['arm'])) or 1.0

    def _camera_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arm = self.orbit['arm']
        forward = -arm / np.linalg.norm(arm)
        right = np.cross(self.axis, forward)
        right /= np.linalg.norm(right)
        return forward, right, np.cross(forward, right)

    def move(self, orbit: tuple[float, float] = (0.0, 0.0), pan: tuple[float, float] = (0.0, 0.0),
             zoom: float = 1.0) -> None:
        """Turn the camera about the scene (orbit: pixels dragged), slide it (pan:
        pixels) or move it nearer (zoom < 1) or away; the image restarts."""
        orbit_px = [_number('orbit', v) for v in orbit]
        pan_px = [_number('pan', v) for v in pan]
        zoom = _number('zoom', zoom)
        if not 0.01 <= zoom <= 100:
            raise ViewError(f'"zoom" must be in [0.01, 100], got {zoom:g}')
        arm = self.orbit['arm']
        # orbit: yaw about the axis, pitch about the camera's right, short of the poles
        yaw, pitch = -orbit_px[0] * 0.01, orbit_px[1] * 0.01  # dragging down looks from above
        arm = _rotate(arm, self.axis, yaw)
        _, right, _ = self._camera_frame()
        polar = math.acos(np.clip(np.dot(arm, self.axis) / np.linalg.norm(arm), -1, 1))
        pitch = float(np.clip(pitch, math.radians(3) - polar, math.radians(177) - polar))
        arm = _rotate(arm, np.cross(self.axis, -arm / np.linalg.norm(arm)), pitch) \
            if abs(pitch) > 0 else arm
        dist = float(np.clip(np.linalg.norm(arm) * zoom, 0.01 * self.distance0,
                             100 * self.distance0))
        arm = arm / np.linalg.norm(arm) * dist
        self.orbit['arm'] = arm
        if pan_px[0] or pan_px[1]:
            _, right, up = self._camera_frame()
            fov = float(self.params[f'{self.sensor_id}.x_fov'][0])
            per_px = 2 * dist * math.tan(math.radians(fov) / 2) / self.res[0]
            self.orbit['target'] = self.orbit['target'] + per_px * (-pan_px[0] * right +
                                                                    pan_px[1] * up)
        t = self.orbit['target']
        o = t + self.orbit['arm']
        self.camera_to_world = np.array(self.mi.ScalarTransform4f().look_at(
            origin=[float(c) for c in o], target=[float(c) for c in t],
            up=[float(c) for c in self.axis]).matrix, np.float64)
        if self._split():
            # the hybrid's strands are split for the camera: grown anew for this one
            self._load(self.look_tree())
        else:
            self._push_camera()
        self.reset()

    def _split(self) -> bool:
        """Whether a coat of the scene is split by the hybrid for the camera."""
        return any(is_coat(s.bsdf()) and s.bsdf().split for s in self.scene.shapes())

    def _push_camera(self) -> None:
        assert self.camera_to_world is not None  # the camera has moved
        self.params[f'{self.sensor_id}.to_world'] = self.mi.ScalarTransform4f(
            self.camera_to_world.astype(np.float32).tolist())
        self.params.update()

    # -- the image -------------------------------------------------------------

    def reset(self) -> None:
        self.acc: Optional[np.ndarray] = None
        self.spp = 0

    def render_frame(self) -> int:
        """Add one sample per pixel to the image; its spp so far."""
        import drjit as dr
        if self._frozen is None:
            self._frozen = frame_function(self.mi)
        img = self._frozen(self.scene, self.spp + 1)
        dr.eval(img)
        img = np.asarray(img, np.float32)
        self.acc = img.astype(np.float64) if self.acc is None else self.acc + img
        self.spp += 1
        return self.spp

    def image(self) -> np.ndarray:
        """The accumulated mean image (H, W, 3), linear float32."""
        if self.acc is None:
            return np.zeros((self.res[1], self.res[0], 3), np.float32)
        return (self.acc / self.spp).astype(np.float32)

    def save(self, folder: str) -> list[str]:
        """Write the image (EXR and PNG) and the look (XML) as ``STEM-NNN.*`` under
        ``folder``; the three paths. Names come from the scene, never from outside."""
        folder = os.path.abspath(folder)
        n = 1
        taken = set(os.listdir(folder)) if os.path.isdir(folder) else set()
        while any(f'{self.stem}-{n:03d}{ext}' in taken for ext in ('.exr', '.png', '.xml')):
            n += 1
        paths = [os.path.join(folder, f'{self.stem}-{n:03d}{ext}')
                 for ext in ('.exr', '.png', '.xml')]
        img = self.image()
        text = xmlscene.to_text(self.look_tree(folder), self.head)
        with atomic_outputs(paths) as (exr, png, xml):
            write_exr(exr, img, {'scene': os.path.basename(paths[2]), 'spp': str(self.spp)})
            write_png(png, tonemap(img))
            with open(xml, 'w', encoding='utf-8') as f:
                f.write(text)
        return paths


def _opaque(value: Any) -> Any:
    """``value`` (a Dr.Jit array) made opaque: a new value of a parameter is then an
    input of the frozen render, not a constant that it would record anew."""
    import drjit as dr
    dr.make_opaque(value)
    return value


class Frames:
    """f(scene, seed) of :func:`frame_function`: a frozen render of 1 spp where Dr.Jit
    records one (``frozen``, its ``n_recordings`` for the tests; None once it fell
    back), else traced."""

    def __init__(self, mi: ModuleType, traced: Callable[[Any, int], Any],
                 frozen: Optional[Callable[..., Any]]) -> None:
        self.mi, self.traced, self.frozen = mi, traced, frozen

    def __call__(self, scene: Any, seed: int) -> Any:  # an mi.Scene; an mi.TensorXf
        import drjit as dr
        mi = self.mi
        if self.frozen is None:
            return self.traced(scene, seed)
        try:
            return self.frozen(scene, dr.opaque(mi.UInt32, seed))
        except RuntimeError as e:
            why = str(e.__cause__ or '')
            if 'validate()' not in why:
                raise
            self.frozen = None
            mi.Log(mi.LogLevel.Warn, 'fakefur view: frames are traced, not frozen (slower):'
                   ' a plugin that the scene does not hold is alive in this process, and '
                   'Dr.Jit cannot freeze a render that reaches it')
            return self.traced(scene, seed)


def frame_function(mi: ModuleType) -> Frames:
    """f(scene, seed): a 1-spp render of ``scene``. In JIT variants a frozen function
    (``dr.freeze``), the seed an opaque UInt32 so that each frame replays the one
    recording; it holds to one scene and one film size (a new one for others). In
    scalar variants, which Dr.Jit cannot freeze, plain ``mi.render``.

    Dr.Jit refuses to record a render whose call on BSDFs (or other plugins) reaches
    an object that the scene does not hold: one alive elsewhere in the process (a
    BSDF loaded on its own, another scene). Then f warns once and renders each frame
    traced, as mi.render does."""
    import drjit as dr

    def traced(scene: Any, seed: int) -> Any:  # an mi.Scene; an mi.TensorXf
        return mi.render(scene, spp=1, seed=seed)

    return Frames(mi, traced, dr.freeze(traced) if dr.is_jit_v(mi.Float) else None)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``v`` turned by ``angle`` about the unit ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1 - c)
