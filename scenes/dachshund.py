"""The Dachshund scenes of the case study as Python dict scenes.

The same scenes as ``scenes/dachshund_*.xml``, for users who script:

    import mitsuba as mi; mi.set_variant('llvm_ad_rgb')
    import fakefur_mi
    from fakefur_mi.scenes import dachshund
    scene = mi.load_dict(dachshund.make_scene('fig4'))

``make_scene(name, **params)`` takes the parameters that the XML scene declares
with ``<default>`` (``density`` for all of them), as numbers or strings, and
raises on a name the scene does not declare, as ``mi.load_file`` does.

Table 1 of the case study, and how it maps to Mitsuba (docs/case-study.md, "Lights"):
hair area 0.15, 100 hairs, density 1.0, Kd 0.5, Ks 0.5, Kd_skin 1.0, tangent
(1, 1, 3) (here the mesh's per-vertex hair direction instead), light position
(1, 1, 1) and observer (1, 1, -45), ambient, diffuse and specular light 0.3,
0.3 and 1.0.
"""

import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
MESH = os.path.join(HERE, 'meshes', 'dachshund.ply')
FLOOR_Y = -4.73  # just below the paws (the mesh spans y in [-4.717, 4.717])

# The figures' coat density (calibration, README "The case study"): Table 1's
# D = 1 (D A_h = 0.15) hides 14 % of the skin face-on under MODEL.md's opacity,
# while the case study's figures are named by, and show, their fur colour.
FIGURE_DENSITY = 20.0

# The close-up's fur layer past the skin (the coat's ``shell``; docs/user-guide.md,
# "The fur layer past the skin") needs the hairs' length, which Table 1 does not give:
# hairs 0.3 long (about 7 mm on this 28-unit dog), tapering 2:1, with Table 1's area
# A_h = l (r_b + r_t) = 0.15. At the close-up's scale the layer stands 5-10 pixels past the outline; in the
# figures it would be 1-2 pixels, and they keep Goldman's skin alone.
HAIR_LENGTH = 0.3
HAIR_AREA = 0.15

# The hybrid's coat (the coat's ``hybrid``): strands need a hair that is thin against a
# pixel, which Table 1's area is not (A_h = 0.15 as hairs 0.3 long is 0.5 wide). Hairs
# 0.3 long, radius 4e-4 at the root and 2e-4 at the tip, at D = 6000 per unit area:
# D A_h = 1.08; 1.9 million hairs over the dog. The close-up's camera at 640x400 sees
# about three hairs per pixel face-on: the coat's ramp (1 to 4) and its outline are
# strands.
HYBRID_COAT = dict(density=6000.0, length=0.3, radius_base=4e-4, radius_tip=2e-4)

# Colours of the case study's figures, sRGB 8-bit (hair, skin).
FIGURES = {
    'fig4': ((209, 146, 117), (255, 182, 193)),
    'fig5': ((218, 165, 32), (255, 140, 0)),
    'fig6': ((244, 164, 96), (255, 182, 193)),
}

# Table 1's light position (1, 1, 1) is read in the viewer's frame (OpenGL eye
# space: x right, y up, z towards the viewer). The camera looks along +z with
# world -x to its right, so that light comes from world (-1, 1, -1).
KEY_FROM = (-1.0, 1.0, -1.0)
AMBIENT = 0.3                  # OpenGL ambient light 0.3 -> constant radiance 0.3
IRRADIANCE = 0.3 * math.pi     # OpenGL diffuse light 0.3 -> irradiance 0.3 pi

# name -> scene settings; 'fig*' share Table 1's camera and lights.
SCENES = {
    **{name: dict(colors=cols, origin=(1, 1, -45), target=(0, 0, 0), fov=42.0,
                  size=(640, 320), key_from=KEY_FROM, irradiance=IRRADIANCE,
                  ambient=AMBIENT, floor=0.45, density=FIGURE_DENSITY)
       for name, cols in FIGURES.items()},
    # the head and shoulder against the sky: the silhouettes, where alpha -> 1
    'closeup': dict(colors=FIGURES['fig4'], origin=(22.0, 6.0, -15.0), target=(9.0, 2.5, 0.0),
                    fov=40.0, size=(640, 400), key_from=KEY_FROM, irradiance=IRRADIANCE,
                    ambient=AMBIENT, floor=0.45, density=FIGURE_DENSITY, layer=True),
    # the close-up with a thin-haired coat as the hybrid: strands where the camera
    # resolves hairs and at the outline, fake fur for the rest
    'hybrid': dict(colors=FIGURES['fig4'], origin=(22.0, 6.0, -15.0), target=(9.0, 2.5, 0.0),
                   fov=40.0, size=(640, 400), key_from=KEY_FROM, irradiance=IRRADIANCE,
                   ambient=AMBIENT, floor=0.45, density=HYBRID_COAT['density'],
                   hybrid=True),
    # lit from behind and above, across the hair: the coat's forward scattering
    # makes a rim of light along the back and the head
    'backlit': dict(colors=FIGURES['fig4'], origin=(1, 14, -43), target=(0, 0, 0), fov=42.0,
                    size=(640, 320), key_from=(0.0, 0.6, 1.0), irradiance=6 * IRRADIANCE,
                    ambient=AMBIENT / 4, floor=0.1, density=FIGURE_DENSITY),
}


def rgb(srgb8):
    from fakefur_mi import srgb8_to_linear
    return {'type': 'rgb', 'value': list(srgb8_to_linear(*srgb8))}


def fur(hair, skin, density, layer=False, hybrid=False):
    """Table 1's fakefur, with the hair direction from the mesh; with ``layer``, its
    area as hairs HAIR_LENGTH long, the fur layer past the skin and curved skin; with
    ``hybrid``, HYBRID_COAT's thin hairs as the hybrid (over curved skin)."""
    d = {
        'type': 'fakefur',
        'hair_color': rgb(hair),
        'skin_color': rgb(skin),
        'kd': 0.5, 'ks': 0.5, 'kd_skin': 1.0,
        'density': density, 'hair_area': HAIR_AREA, 'hair_count': 100,
        'tangent': {'type': 'mesh_attribute', 'name': 'vertex_hair'},
        'tangent_space': 'world',
    }
    if layer:
        width = HAIR_AREA / HAIR_LENGTH  # r_b + r_t
        d.pop('hair_area')
        d.update(length=HAIR_LENGTH, radius_base=width * 2 / 3, radius_tip=width / 3,
                 shell=True, curved=True)
    if hybrid:
        d.pop('hair_area')
        d.update({k: v for k, v in HYBRID_COAT.items() if k != 'density'}, hybrid=True,
                 curved=True)
    return d


def make_scene(name, density=None):
    """The dict scene ``name`` (fig4, fig5, fig6, closeup, hybrid, backlit)."""
    import mitsuba as mi
    if name not in SCENES:
        raise ValueError(f'unknown Dachshund scene "{name}"; one of {", ".join(SCENES)}')
    s = SCENES[name]
    density = s['density'] if density is None else float(density)
    hair, skin = s['colors']
    T = mi.ScalarTransform4f
    return {
        'type': 'scene',
        'integrator': {'type': 'path', 'max_depth': 6},
        'sensor': {
            'type': 'perspective', 'fov': s['fov'],
            'to_world': T().look_at(origin=list(s['origin']), target=list(s['target']),
                                    up=[0, 1, 0]),
            'sampler': {'type': 'independent', 'sample_count': 256},
            'film': {'type': 'hdrfilm', 'width': s['size'][0], 'height': s['size'][1],
                     'rfilter': {'type': 'gaussian'}},
        },
        'dog': {'type': 'ply', 'filename': MESH,
                'bsdf': fur(hair, skin, density, s.get('layer', False),
                            s.get('hybrid', False))},
        'floor': {'type': 'rectangle',
                  'to_world': T().translate([0, FLOOR_Y, 0]).rotate([1, 0, 0], -90).scale(500),
                  'bsdf': {'type': 'diffuse', 'reflectance': {'type': 'rgb',
                                                              'value': [s['floor']] * 3}}},
        'key': {'type': 'directional', 'direction': [-c for c in s['key_from']],
                'irradiance': {'type': 'rgb', 'value': [s['irradiance']] * 3}},
        'ambient': {'type': 'constant', 'radiance': {'type': 'rgb', 'value': [s['ambient']] * 3}},
    }
