"""A crowd of Dachshunds on a field, each with a coat of its own, under one fakefur coat.

``fakefur render scenes/crowd.py -D count=16`` (1 to 101, default 101). The dogs stand
one to a cell of a grid (fakefur_mi.plugins.fakefur_herd.layout), each at a yaw of its own, placed as
``instance``s of one mesh; the coat's colour, skin, density and hair direction are
``fakefur_herd`` textures that read the dog and its pattern from the point's position
(fakefur_mi/plugins/fakefur_herd.py). ``-D layer=true`` gives every dog its own mesh and the fur layer.
scenes/crowd.xml is this scene at 101 dogs (scenes/make_crowd.py writes it).
"""

import math

from fakefur_mi.plugins import fakefur_herd as crowd
from fakefur_mi.scenes.dachshund import FLOOR_Y, HYBRID_COAT, MESH

ELEVATION = 35.0   # degrees the camera looks down on the field
FOV = 40.0


def coat(count, seed, layer, instanced=True, density=HYBRID_COAT['density']):
    """The one coat of the crowd: HYBRID_COAT's thin hairs at ``density`` (D, hairs per
    unit area), every hair parameter that differs by dog a fakefur_herd texture."""
    def herd(channel):
        d = {'type': 'fakefur_herd', 'count': count, 'seed': seed, 'channel': channel}
        if channel == 'density':
            d['density'] = float(density)
        if channel == 'tangent' and not instanced:
            d['instanced'] = False
        return d
    c = {'type': 'fakefur', 'kd': 0.5, 'ks': 0.5,
         'hair_color': herd('hair_color'), 'skin_color': herd('skin_color'),
         'density': herd('density'), 'length': HYBRID_COAT['length'],
         'radius_base': HYBRID_COAT['radius_base'], 'radius_tip': HYBRID_COAT['radius_tip'],
         'tangent': herd('tangent'), 'tangent_space': 'world'}
    if layer:
        c.update(shell=True, curved=True)
    return c


def camera(count):
    """A look down on the whole field from its front, framing every cell."""
    import mitsuba as mi
    cols, rows = crowd.grid(count)
    w, d = cols * crowd.CELL, rows * crowd.CELL
    half = math.radians(FOV / 2)
    e = math.radians(ELEVATION)
    # far enough that the field's width and its foreshortened depth fit the frame, with
    # room for the front row, which is nearer
    dist = 1.3 * max(0.5 * w / math.tan(half),
                     0.5 * d * math.sin(e) / math.tan(half * 9 / 16), 30.0)
    origin = [0.0, dist * math.sin(e), -dist * math.cos(e)]
    return mi.ScalarTransform4f().look_at(origin=origin, target=[0, 0, 0], up=[0, 1, 0])


def number(name, value):
    """A -D value as a float, or one line that names it."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f'crowd: "{name}" must be a number, got "{value}"') from None


def whole(name, value):
    """A -D value as a whole number, or one line that names it."""
    x = number(name, value)
    if not math.isfinite(x) or x != int(x):
        raise ValueError(f'crowd: "{name}" must be a whole number, got "{value}"')
    return int(x)


def make_scene(count=101, seed=0, layer=False, instanced=None, width=960, height=540,
               spp=16, density=HYBRID_COAT['density']):
    """The crowd of ``count`` dogs; ``layer``: the fur layer, over dogs that are meshes
    of their own; ``instanced`` (default: without the layer) one mesh placed by
    ``instance``s, else a mesh per dog; ``density``: the coat's full D (hairs per unit
    area; the mesh is about 3 cm to the unit, docs/design-notes.md)."""
    import mitsuba as mi
    count, seed, width, height, spp = (whole(n, v) for n, v in (
        ('count', count), ('seed', seed), ('width', width), ('height', height), ('spp', spp)))
    if not 1 <= count <= 101:
        raise ValueError(f'crowd: "count" must be 1 to 101, got {count}')
    if not number('density', density) > 0:
        raise ValueError(f'crowd: "density" must be > 0 (hairs per unit area), got {density}')
    instanced = not layer if instanced is None else bool(instanced)
    if layer and instanced:
        raise ValueError('crowd: the fur layer grows over meshes of their own: '
                         '"layer" needs "instanced" false')
    T = mi.ScalarTransform4f
    dogs = crowd.layout(count, seed)
    scene = {
        'type': 'scene',
        'integrator': {'type': 'path', 'max_depth': 4},
        'sensor': {'type': 'perspective', 'fov': FOV, 'to_world': camera(count),
                   'sampler': {'type': 'independent', 'sample_count': int(spp)},
                   'film': {'type': 'hdrfilm', 'width': int(width), 'height': int(height),
                            'rfilter': {'type': 'gaussian'}}},
        'coat': coat(count, seed, layer, instanced, density),
        'field': {'type': 'rectangle',
                  'to_world': T().translate([0, FLOOR_Y, 0]).rotate([1, 0, 0], -90).scale(2000),
                  'bsdf': {'type': 'diffuse',
                           'reflectance': {'type': 'rgb', 'value': [0.16, 0.24, 0.08]}}},
        'sun': {'type': 'directional', 'direction': [0.4, -1.0, 0.6],
                'irradiance': {'type': 'rgb', 'value': [2.6, 2.5, 2.3]}},
        'sky': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': [0.32, 0.36, 0.42]}},
    }
    if instanced:  # one mesh, placed by instances
        scene['dachshund'] = {'type': 'shapegroup', 'dog': {
            'type': 'ply', 'filename': MESH, 'bsdf': {'type': 'ref', 'id': 'coat'}}}
    for i, dog in enumerate(dogs):
        to_world = T().translate([dog.x, 0.0, dog.z]).rotate([0, 1, 0],
                                                             math.degrees(dog.yaw))
        if not instanced:
            scene[f'dog_{i:03d}'] = {'type': 'ply', 'filename': MESH, 'to_world': to_world,
                                     'bsdf': {'type': 'ref', 'id': 'coat'}}
        else:
            scene[f'dog_{i:03d}'] = {'type': 'instance', 'to_world': to_world,
                                     'shapegroup': {'type': 'ref', 'id': 'dachshund'}}
    return scene
