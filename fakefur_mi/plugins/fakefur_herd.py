"""
.. _texture-fakefur_herd:

A crowd's coats under one fakefur coat (:monosp:`fakefur_herd`)
----------------------------------------------------------------

.. pluginparameters::

 * - count
   - |int|
   - The crowd's dogs: the grid they stand on and their placements follow it
     (:py:func:`fakefur_mi.plugins.fakefur_herd.layout`).
 * - seed
   - |int|
   - The layout's seed. (Default: 0)
 * - channel
   - |string|
   - Which of the coat's parameters this texture is: ``hair_color`` or ``skin_color``
     (the dog's colouring and its pattern), ``density`` (D thinned to 40 % under the
     belly and down the legs) or ``tangent`` (the mesh's ``vertex_hair`` turned by the
     dog's yaw).
 * - density
   - |float|
   - D, the coat's full density, with the ``density`` channel. (Default: 1)
 * - instanced
   - |bool|
   - With ``tangent``: the dogs are instances of one mesh (``instance``), or meshes of
     their own placed by their ``to_world``. (Default: true)

Dr.Jit traces a Python BSDF's methods once for every instance that a call can reach,
so a scene with a fakefur coat per dog compiles for as long as it has dogs
(``benchmarks/crowd.py``). A crowd has one coat instead, whose parameters vary by dog
through these textures: each reads, from a point's world position, which dog it is on
(the dogs stand one to a cell of a square grid on the field, :py:func:`layout`), where
that point is on the dog (its position in the dog's own frame), and that dog's coat:
one of eight colourings (the case study's three, red, black, chocolate, cream, wild
boar) in a shade of its own, and a pattern, ``dapple`` (irregular light patches, as the
merle gene gives), ``brindle`` (dark streaks across the body), ``piebald`` (large white
patches over pink skin) or ``solid``, as value noise in the dog's frame with a seed of
its own. The ``tangent`` channel reads the attribute at the point in the mesh's frame:
on an instance, Mitsuba 3.9 interpolates a mesh attribute from the world-space hit point
against the mesh's own vertices, and reads wrong values there. The textures need the
placements that :py:func:`layout` gives (``scenes/crowd.py`` builds the scene from it); a
dog moved by hand keeps the coat of its cell.

.. tabs::

    .. code-tab:: xml

        <bsdf type="fakefur" id="coat">
            <texture type="fakefur_herd" name="hair_color">
                <integer name="count" value="101"/>
                <string name="channel" value="hair_color"/>
            </texture>
            <texture type="fakefur_herd" name="tangent">
                <integer name="count" value="101"/>
                <string name="channel" value="tangent"/>
            </texture>
            <string name="tangent_space" value="world"/>
        </bsdf>

    .. code-tab:: python

        'type': 'fakefur', 'tangent_space': 'world',
        'hair_color': {'type': 'fakefur_herd', 'count': 101, 'channel': 'hair_color'},
        'tangent': {'type': 'fakefur_herd', 'count': 101, 'channel': 'tangent'}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Sequence, Union

import drjit as dr
import numpy as np

import mitsuba as mi

from . import PluginBase, variant_class

CELL = 36.0         # each dog in a square cell: the Dachshund is 28.2 long, any yaw fits
JITTER = 3.5        # how far a dog may stand from its cell's centre (14.1 + 3.5 < 18)
ASPECT = 1.1        # the field's columns against its rows: 16:9 from 35 degrees above
PATTERNS = ('solid', 'dapple', 'brindle', 'piebald')
CHANNELS = ('hair_color', 'skin_color', 'density', 'tangent')
NOISE_OFFSET = 4096.0  # keeps the noise's lattice coordinates positive
BELLY_Y = (-4.7, -1.2)  # the dog's frame: paws to belly line, where the coat thins
THIN = 0.4          # the coat's density at the paws, against its full D

# Colourings, sRGB 8-bit (hair, skin): the case study's three figures, then the
# Dachshund's own coat colours (red, black and tan's black, chocolate, cream, wild boar).
COLOURINGS = {
    'figure 4': ((209, 146, 117), (255, 182, 193)),
    'figure 5': ((218, 165, 32), (255, 140, 0)),
    'figure 6': ((244, 164, 96), (255, 182, 193)),
    'red': ((150, 68, 34), (214, 150, 140)),
    'black': ((28, 22, 20), (120, 96, 96)),
    'chocolate': ((88, 52, 34), (170, 120, 112)),
    'cream': ((236, 206, 160), (250, 200, 190)),
    'wild boar': ((96, 76, 58), (150, 118, 108)),
}
WHITE = (238, 236, 230)     # piebald's white hair; its skin is pink
PINK = (250, 190, 185)


@dataclass
class Dog:
    """One dog of the crowd: where it stands, which way it faces, its coat."""
    x: float
    z: float
    yaw: float          # radians about +y
    colouring: str
    pattern: str
    seed: int
    tint: float         # the dog's own shade of its colouring (its hair times this)


def grid(count: int) -> tuple[int, int]:
    """(columns, rows) of the field for ``count`` dogs."""
    cols = max(1, int(math.ceil(math.sqrt(count * ASPECT))))
    return cols, int(math.ceil(count / cols))


def shade(k: int) -> float:
    """The brightness of the k-th dog of a colouring: 13 levels 0.055 apart (1 down to
    0.34; none above 1, where a light coat's red would clip), in a scrambled order."""
    return 1.0 - 0.055 * ((5 * k) % 13)


def layout(count: int, seed: int = 0) -> list[Dog]:
    """The dogs of a crowd of ``count``: dog i in cell (i % columns, i // columns),
    centred on the origin, odd rows shifted by half a cell, a little off its cell's
    centre, at a yaw of its own, with
    the colourings and the patterns taken in turn (so that neighbours differ), a
    pattern seed of its own, and a shade: the dogs that share a colouring (up to 13 of
    101) are 5.5 % or more apart in brightness."""
    if not (isinstance(count, int) and 1 <= count):
        raise ValueError(f'crowd: "count" must be a whole number >= 1, got {count!r}')
    cols, rows = grid(count)
    rng = np.random.default_rng(seed)
    names = list(COLOURINGS)
    dogs = []
    for i in range(count):
        c, r = i % cols, i // cols
        k = i // len(names)  # the how-many-th dog of its colouring
        jx, jz = rng.uniform(-JITTER, JITTER, 2)
        dogs.append(Dog(x=float((c - (cols - 1) / 2 + 0.5 * (r % 2)) * CELL + jx),
                        z=float((r - (rows - 1) / 2) * CELL + jz),
                        yaw=float(rng.uniform(-math.pi, math.pi)),
                        colouring=names[i % len(names)],
                        pattern=PATTERNS[(i // len(names) + i) % len(PATTERNS)],
                        seed=int(rng.integers(0, 2 ** 16)),
                        tint=shade(k)))
    return dogs


def srgb8(c: Sequence[int]) -> tuple[float, ...]:
    from ..params import srgb8_to_linear
    return tuple(float(v) for v in srgb8_to_linear(*c))


def coat_colours(dog: Dog) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(hair, skin, pattern hair, pattern skin) in linear RGB: the pattern's colours are
    what its mask blends towards (light for dapple, dark for brindle, white over pink
    for piebald; the base colours again for solid)."""
    hair, skin = (np.array(srgb8(c)) for c in COLOURINGS[dog.colouring])
    hair = np.clip(hair * dog.tint, 0.0, 1.0)
    if dog.pattern == 'dapple':  # the merle gene dilutes the pigment in patches
        return hair, skin, 0.3 * hair + 0.7 * np.array(srgb8((170, 170, 178))), skin
    if dog.pattern == 'brindle':
        return hair, skin, 0.3 * hair, skin
    if dog.pattern == 'piebald':
        return hair, skin, np.array(srgb8(WHITE)), np.array(srgb8(PINK))
    return hair, skin, hair, skin


def noise_offset(dog: Dog) -> np.ndarray:
    """Where the dog's pattern lies in the noise: a shift of its own, from its seed."""
    return np.random.default_rng(dog.seed).uniform(0.0, 256.0, 3) + NOISE_OFFSET


# -- the pattern, as plain Dr.Jit arithmetic (tests/test_crowd.py has a numpy twin) --

def _u32(x: Union[int, mi.UInt32]) -> Union[int, mi.UInt32]:
    """x wrapped to 32 bits: Dr.Jit's UInt32 wraps by itself, a Python int does not."""
    return x & 0xFFFFFFFF if isinstance(x, int) else x


def lattice_hash(ix: Union[int, mi.UInt32], iy: Union[int, mi.UInt32],
                 iz: Union[int, mi.UInt32]) -> mi.Float:
    """A value in [0, 1) for integer lattice coordinates (UInt32 or int): a
    multiply-xorshift hash."""
    h = _u32(_u32(ix * 73856093) ^ _u32(iy * 19349663) ^ _u32(iz * 83492791))
    h = _u32((h ^ (h >> 13)) * 1274126177)
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) * (1.0 / 16777216.0)


def value_noise(x: mi.Float, y: mi.Float, z: mi.Float) -> mi.Float:
    """Smooth value noise in [0, 1]: the lattice hash interpolated with smoothstep."""
    fx, fy, fz = dr.floor(x), dr.floor(y), dr.floor(z)
    tx, ty, tz = x - fx, y - fy, z - fz
    sx, sy, sz = (t * t * (3.0 - 2.0 * t) for t in (tx, ty, tz))
    to_int = int if isinstance(fx, float) else mi.UInt32
    ix, iy, iz = to_int(fx), to_int(fy), to_int(fz)
    acc = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = ((sx if dx else 1.0 - sx) * (sy if dy else 1.0 - sy) *
                     (sz if dz else 1.0 - sz))
                acc += w * lattice_hash(ix + dx, iy + dy, iz + dz)
    return acc


def _smoothstep(a: float, b: float, x: mi.Float) -> mi.Float:
    t = dr.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def pattern_mask(q: mi.Vector3f, pattern: mi.Float, offset: mi.Vector3f) -> mi.Float:
    """How much of the pattern's colour a point takes, in [0, 1]: q the point in the
    dog's frame (x nose to tail, y up), ``pattern`` its index in PATTERNS, ``offset`` the
    dog's own shift of the noise (its seed)."""
    def noise(freq: float) -> mi.Float:
        return value_noise(q.x * freq + offset.x, q.y * freq + offset.y,
                           q.z * freq + offset.z)
    dapple = _smoothstep(0.58, 0.66, noise(0.55))
    brindle = _smoothstep(0.5, 0.9, dr.sin(q.x * 4.5 + 10.0 * noise(0.5)))
    piebald = _smoothstep(0.55, 0.6, noise(0.16))
    return dr.select(pattern == 1, dapple,
                     dr.select(pattern == 2, 0.85 * brindle,
                               dr.select(pattern == 3, piebald, 0.0)))


def thinning(q: mi.Vector3f) -> mi.Float:
    """The coat's density against its full D in the dog's frame: THIN at the paws,
    rising to 1 at the belly line."""
    return THIN + (1.0 - THIN) * _smoothstep(BELLY_Y[0], BELLY_Y[1], q.y)


# -- the texture --------------------------------------------------------------

class FakeFurHerdTexture(PluginBase):
    """The methods of the ``fakefur_herd`` texture (see the module's doc)."""

    def __init__(self, props: mi.Properties) -> None:
        mi.Texture.__init__(self, props)
        self.m_count = int(props.get('count'))
        self.m_seed = int(props.get('seed', 0))
        self.m_channel = props.get('channel')
        if self.m_channel not in CHANNELS:
            raise ValueError(f'fakefur_herd: "channel" must be one of {", ".join(CHANNELS)}, '
                             f'got "{self.m_channel}"')
        self.m_density = float(props.get('density', 1.0))
        # the tangent channel: on instances (the mesh in its own frame) or on meshes
        # placed by their own to_world (world-space vertices, mesh-frame attributes)
        self.m_instanced = bool(props.get('instanced', True))
        self.m_cols, self.m_rows = grid(self.m_count)
        dogs = layout(self.m_count, self.m_seed)
        colours = [coat_colours(d) for d in dogs]
        which = 0 if self.m_channel == 'hair_color' else 1
        arrays = {'x': [d.x for d in dogs], 'z': [d.z for d in dogs],
                  'cos': [math.cos(d.yaw) for d in dogs],
                  'sin': [math.sin(d.yaw) for d in dogs],
                  'pattern': [PATTERNS.index(d.pattern) for d in dogs]}
        off = np.array([noise_offset(d) for d in dogs])
        arrays.update(ox=off[:, 0], oy=off[:, 1], oz=off[:, 2])
        self.m_scalar = mi.Float is float
        self.m_arrays = {k: (np.asarray(v, np.float64) if self.m_scalar else
                             mi.Float(np.asarray(v, np.float32)))
                         for k, v in arrays.items()}
        # the two colours per dog the pattern blends, as the variant's spectra take them
        self.m_colours = [self._spectra([c[which] for c in colours]),
                          self._spectra([c[which + 2] for c in colours])]
        self.m_tangent = (mi.load_dict({'type': 'mesh_attribute', 'name': 'vertex_hair'})
                          if self.m_channel == 'tangent' else None)

    def _spectra(self, rgbs: Sequence[np.ndarray]) -> list[Any]:
        """Per-dog colours: linear RGB in RGB variants, luminance in mono, the sRGB
        model's coefficients (Jakob and Hanika 2019) in spectral variants."""
        c3 = np.asarray(rgbs, np.float64)
        if mi.is_spectral:
            c3 = np.array([list(mi.srgb_model_fetch(mi.ScalarColor3f(*c))) for c in c3])
        elif mi.is_monochromatic:
            c3 = c3 @ np.array([0.2126, 0.7152, 0.0722])[:, None]
        cols = c3.reshape(len(c3), -1).T
        return [c if self.m_scalar else mi.Float(c.astype(np.float32)) for c in cols]

    def _take(self, values: Any, index: mi.UInt32, active: mi.Bool) -> mi.Float:
        if self.m_scalar:
            return float(values[int(index)])
        return dr.gather(mi.Float, values, index, active)

    def _dog(self, p: mi.Point3f, active: mi.Bool) -> tuple[mi.UInt32, mi.Vector3f]:
        """(index, the point in the dog's frame) of the dog whose cell holds p."""
        r = dr.clip(dr.floor(p.z / CELL + 0.5 * self.m_rows), 0, self.m_rows - 1)
        shift = 0.5 * (r - 2.0 * dr.floor(0.5 * r))  # odd rows: half a cell along x
        c = dr.clip(dr.floor(p.x / CELL + 0.5 * self.m_cols - shift), 0, self.m_cols - 1)
        index = dr.minimum(r * self.m_cols + c, self.m_count - 1)
        index = int(index) if self.m_scalar else mi.UInt32(index)
        a = self.m_arrays
        dx, dz = p.x - self._take(a['x'], index, active), p.z - self._take(a['z'], index, active)
        cs, sn = self._take(a['cos'], index, active), self._take(a['sin'], index, active)
        # world = R_y(yaw) local: local = R_y(-yaw) (p - centre)
        return index, mi.Vector3f(cs * dx - sn * dz, p.y, sn * dx + cs * dz)

    def _mask(self, si: mi.SurfaceInteraction3f,
              active: mi.Bool) -> tuple[mi.UInt32, mi.Vector3f, mi.Float]:
        index, q = self._dog(si.p, active)
        a = self.m_arrays
        offset = mi.Vector3f(*(self._take(a[k], index, active) for k in ('ox', 'oy', 'oz')))
        pattern = self._take(a['pattern'], index, active)
        return index, q, pattern_mask(q, pattern, offset)

    def eval(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.UnpolarizedSpectrum:
        if self.m_channel in ('density', 'tangent'):
            return mi.Color3f(self.eval_3(si, active)) if self.m_channel == 'tangent' \
                else mi.Color3f(self.eval_1(si, active))
        index, _, m = self._mask(si, active)
        base, alt = ([self._take(c, index, active) for c in cols] for cols in self.m_colours)
        mixed = [b + m * (t - b) for b, t in zip(base, alt)]
        if mi.is_spectral:
            return mi.srgb_model_eval(mi.Color3f(*mixed), si.wavelengths)
        return mi.UnpolarizedSpectrum(mixed[0]) if mi.is_monochromatic else mi.Color3f(*mixed)

    def eval_1(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.Float:
        _, q = self._dog(si.p, active)
        return self.m_density * thinning(q)

    def eval_3(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True) -> mi.Color3f:
        """The ``tangent`` channel: the mesh's vertex_hair turned by the dog's yaw. Read
        at the point in the mesh's own frame: Mitsuba (3.9) interpolates a mesh
        attribute from si.p, which is in world space on an instance, against the
        mesh's own vertices, and reads the wrong values there."""
        if self.m_scalar and si.shape is None:  # no mesh to read (a load-time probe)
            return mi.Color3f(0.0)
        index, q = self._dog(si.p, active)
        assert self.m_tangent is not None  # the tangent channel's
        if self.m_instanced:
            world = si.p
            si.p = mi.Point3f(q)  # for the attribute's lookup alone
            h = mi.Vector3f(self.m_tangent.eval_3(si, active))
            si.p = world
        else:
            h = mi.Vector3f(self.m_tangent.eval_3(si, active))
        a = self.m_arrays
        cs, sn = self._take(a['cos'], index, active), self._take(a['sin'], index, active)
        return mi.Color3f(cs * h.x + sn * h.z, h.y, -sn * h.x + cs * h.z)

    def mean(self) -> float:
        return self.m_density if self.m_channel == 'density' else 0.5

    def is_spatially_varying(self) -> bool:
        return True

    def traverse(self, callback: mi.TraversalCallback) -> None:
        pass

    def parameters_changed(self, keys: Sequence[str] = ()) -> None:
        pass

    def to_string(self) -> str:
        return (f'FakeFurHerd[count = {self.m_count}, seed = {self.m_seed}, '
                f'channel = "{self.m_channel}"]')


def make_herd_texture_class(mi: ModuleType) -> type:
    """The ``fakefur_herd`` texture class for the active Mitsuba variant."""
    return variant_class(mi.Texture, FakeFurHerdTexture, 'FakeFurHerd')
