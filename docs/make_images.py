"""Render the README's pictures into docs/images/.

- ``strip_<param>.png``: one strip per fakefur parameter, a furred sphere under
  the case study's lights, the parameter swept left to right;
- ``figures.png``: the case study's Figures 4, 5 and 6 (``fakefur figures``);
- ``turntable.gif`` / ``turntable_sheet.png``: Figure 4 with a full coat, orbited;
- ``closeup.png``, ``backlit.png``: the two scenes beyond the case study;
- ``comb.png``: combing a third-party mesh; ``spread.png``: the spread of hair
  directions on it, beside the hybrid.

    .venv/bin/python docs/make_images.py [--spp 64] [--only strips|scenes]
"""

import argparse
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, 'images')
sys.path.insert(0, ROOT)

# Each strip: (file name, title, [(caption, fakefur parameters)]); BASE underneath.
BASE = {'density': 4.0}
F4, F5, F6 = (209, 146, 117), (218, 165, 32), (244, 164, 96)


def sweep(key, values, fmt='{:g}', **fixed):
    return [(f'{key} {fmt.format(v)}', dict(fixed, **{key: v})) for v in values]


STRIPS = [
    ('density', 'density D, hairs per unit area', sweep('D', (0, 0.5, 2, 8, 32))),
    ('hair_area', 'hair_area A_h, the silhouette of one hair (D = 2)',
     sweep('A_h', (0.02, 0.08, 0.15, 0.5, 2.0), D=2.0)),
    ('hair_count', 'hair_count n_i (D = 3; 0 is the n -> infinity limit)',
     sweep('n', (1, 2, 5, 100, 0), D=3.0)),
    ('kd', 'kd K_d, hair diffuse', sweep('kd', (0.0, 0.25, 0.5, 0.75, 1.0))),
    ('ks', 'ks K_s, hair highlight', sweep('ks', (0.0, 0.25, 0.5, 0.75, 1.0))),
    ('exponent', 'exponent p, highlight width (ks 1)',
     sweep('p', (1.0, 5.0, 20.0, 80.0, 320.0), ks=1.0)),
    ('kd_skin', 'kd_skin K_skin (D = 1)', sweep('kd_skin', (0.0, 0.25, 0.5, 0.75, 1.0), D=1.0)),
    ('shadow', 'shadow s, hair-on-hair shadowing (D = 8)',
     sweep('s', (0.0, 0.25, 0.5, 0.75, 1.0), D=8.0)),
    ('reflect_transmit', 'reflect / transmit rho_r, rho_t, lit from behind and the side (D = 8)',
     [(f'rho_r {r:g}, rho_t {t:g}', {'D': 8.0, 'reflect': r, 'transmit': t, '_backlit': True})
      for r, t in ((1, 0), (1, 0.5), (1, 1), (0.5, 1), (0, 1))]),
    ('surface_attenuation', 'surface_attenuation d (D = 8)',
     sweep('d', (0.0, 0.25, 0.5, 0.75, 1.0), D=8.0)),
    ('surface_cos', 'surface_cos_min, surface_cos_max: where the darkening fades in (D = 8)',
     [(f'w {a:g} .. {b:g}', {'D': 8.0, 'surface_cos_min': a, 'surface_cos_max': b})
      for a, b in ((0.0, 0.01), (0.0, 0.25), (0.0, 0.5), (0.25, 0.75), (0.5, 1.0))]),
    ('tangent', 'tangent T, local frame (x along dp/du, z the normal)',
     [(f'T {t}', {'tangent': t}) for t in ((0, 0, 1), (1, 1, 3), (1, 0, 0.3), (0, 1, 0.3),
                                            (1, 1, 0))]),
    ('tangent_space', 'tangent_space: local, then world',
     [('local (1, 1, 3)', {'tangent': (1, 1, 3)})]
     + [(f'world {t}', {'tangent': t, 'tangent_space': 'world'})
        for t in ((0, 1, 0.3), (1, 0, 0.3), (0, -1, 0.3))]),
    ('spread', 'spread sigma: the hairs\' directions about T, degrees (ks 1, D = 8)',
     sweep('spread', (0.0, 5.0, 10.0, 20.0, 30.0), D=8.0, ks=1.0)),
    ('hair_color', 'hair_color C_h: the fur of figures 4, 5, 6 (D = 8)',
     [(f'sRGB {c}', {'D': 8.0, 'hair_color': c}) for c in (F4, F5, F6)]),
    ('skin_color', 'skin_color C_s: the skin of figures 4 and 5 (D = 1)',
     [(f'sRGB {c}', {'D': 1.0, 'skin_color': c}) for c in ((255, 182, 193), (255, 140, 0))]),
    ('specular_color', 'specular_color C_p (ks 1, D = 8)',
     [(f'sRGB {c}', {'D': 8.0, 'ks': 1.0, 'specular_color': c})
      for c in ((255, 255, 255), F4, (120, 150, 255))]),
]
ALIASES = {'D': 'density', 'A_h': 'hair_area', 'n': 'hair_count', 'p': 'exponent',
           's': 'shadow', 'd': 'surface_attenuation'}


def sphere_scene(mi, fur, backlit=False, res=160):
    from fakefur_mi import srgb8_to_linear
    bsdf = {'type': 'fakefur'}
    for k, v in fur.items():
        if k.endswith('color'):
            bsdf[k] = {'type': 'rgb', 'value': list(srgb8_to_linear(*v))}
        elif k == 'tangent':
            bsdf[k] = [float(c) for c in v]
        elif k == 'hair_count':
            bsdf[k] = int(v)
        else:
            bsdf[k] = v
    key = (0.9, 0.4, 0.8) if backlit else (-1.0, 1.0, -1.0)
    return mi.load_dict({
        'type': 'scene',
        'integrator': {'type': 'path', 'max_depth': 4},
        'sensor': {'type': 'perspective', 'fov': 28,
                   'to_world': mi.ScalarTransform4f().look_at(origin=[0, 0, -5],
                                                              target=[0, 0, 0], up=[0, 1, 0]),
                   'film': {'type': 'hdrfilm', 'width': res, 'height': res,
                            'rfilter': {'type': 'gaussian'}}},
        'ball': {'type': 'sphere', 'bsdf': bsdf},
        'key': {'type': 'directional', 'direction': [-c for c in key],
                'irradiance': (4.0 if backlit else 1.0) * 0.3 * math.pi},
        'ambient': {'type': 'constant', 'radiance': 0.1 if backlit else 0.3},
    })


def make_strips(mi, spp):
    from fakefur_mi.images import hstack, label_image, tonemap, write_png
    for name, title, values in STRIPS:
        panels = []
        for text, v in values:
            fur = dict(BASE)
            fur.update({ALIASES.get(k, k): x for k, x in v.items() if not k.startswith('_')})
            img = np.array(mi.render(sphere_scene(mi, fur, v.get('_backlit', False)), spp=spp))
            panels.append(label_image(tonemap(img), [text], height=24))
        strip = hstack(panels)
        strip = label_image(strip, [title], height=24)
        write_png(os.path.join(OUT, f'strip_{name}.png'), strip)
        print('wrote', f'strip_{name}.png')


def make_scenes(spp):
    from fakefur_mi import cli
    scenes = os.path.join(ROOT, 'scenes')
    run = [
        ['figures', '-o', os.path.join(OUT, 'figures.png'), '--res', '480x240', '--spp', str(spp)],
        ['turntable', os.path.join(scenes, 'dachshund_fig4.xml'),
         '--frames', '24', '--res', '320x160', '--spp', str(spp), '-o',
         os.path.join(OUT, 'turntable.gif')],
    ]
    for name in ('closeup', 'backlit', 'fig4'):
        run.append(['render', os.path.join(scenes, f'dachshund_{name}.xml'), '-o',
                    os.path.join(OUT, f'{name}.exr'), '--spp', str(4 * spp)])
    for args in run:
        if cli.main(args) != 0:
            sys.exit(f'make_images: fakefur {" ".join(args)} failed')
    for name in ('closeup', 'backlit', 'fig4'):
        os.remove(os.path.join(OUT, f'{name}.exr'))  # the PNG is what the README shows


def make_comb(mi, spp):
    """A third-party mesh without UVs (tests/data/cow.obj): the local tangent speckles;
    `fakefur comb` and tangent_space "comb" do not."""
    import tempfile
    from fakefur_mi.comb import comb_mesh_file
    from fakefur_mi.images import hstack, label_image, tonemap, write_png
    cow = os.path.join(ROOT, 'tests', 'data', 'cow.obj')
    T = mi.ScalarTransform4f
    fur = {'type': 'fakefur', 'density': 20.0}
    with tempfile.TemporaryDirectory() as tmp:
        ply = os.path.join(tmp, 'cow.ply')
        comb_mesh_file(cow, ply, comb=(0, 0, -1))
        panels = []
        for text, shape, bsdf in (
                ('tangent_space local (default): speckle', {'type': 'obj', 'filename': cow},
                 fur),
                ('fakefur comb cow.obj --comb 0,0,-1', {'type': 'ply', 'filename': ply},
                 dict(fur, tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'},
                      tangent_space='world')),
                ('tangent_space comb, tangent (0, 0, -1)', {'type': 'obj', 'filename': cow},
                 dict(fur, tangent=[0, 0, -1], tangent_space='comb'))):
            scene = mi.load_dict({
                'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 6},
                'sensor': {'type': 'perspective', 'fov': 32,
                           'to_world': T().look_at(origin=[3.2, 0.6, 1.2],
                                                   target=[0, -0.05, 0], up=[0, 1, 0]),
                           'film': {'type': 'hdrfilm', 'width': 400, 'height': 300}},
                'cow': dict(shape, bsdf=bsdf),
                'key': {'type': 'directional', 'direction': [-1, -1, -0.3],
                        'irradiance': 0.3 * math.pi * 2},
                'ambient': {'type': 'constant', 'radiance': 0.3}})
            img = np.array(mi.render(scene, spp=spp))
            panels.append(label_image(tonemap(img), [text], height=24))
    write_png(os.path.join(OUT, 'comb.png'), hstack(panels))
    print('wrote comb.png')


def make_spread(mi, spp):
    """The spread of hair directions on a third-party mesh (tests/data/cow.obj, combed)
    at mid range, a real coat's density (D A_h 3): fake fur with parallel hairs, with
    hairs spread by 20 degrees, and the hybrid of the spread coat (strands where the
    camera resolves them or sees the coat edge-on, grown with the same spread)."""
    import fakefur_mi
    from fakefur_mi.images import hstack, label_image, tonemap, write_png
    cow = os.path.join(ROOT, 'tests', 'data', 'cow.obj')
    T = mi.ScalarTransform4f
    length, rb, rt = 0.03, 1e-4, 5e-5
    fur = {'type': 'fakefur', 'density': 3.0 / (length * (rb + rt)), 'length': length,
           'radius_base': rb, 'radius_tip': rt, 'tangent_space': 'comb',
           'tangent': [0, 0, -1], 'lift': 20.0, 'ks': 0.6, 'exponent': 40.0,
           'hair_color': {'type': 'rgb', 'value': [0.35, 0.22, 0.12]},
           'skin_color': {'type': 'rgb', 'value': [0.9, 0.6, 0.55]}}
    panels = []
    for text, bsdf in (('spread 0: one highlight, satin', fur),
                       ('spread 20', dict(fur, spread=20.0)),
                       ('spread 20, hybrid (strands near and edge-on)',
                        dict(fur, spread=20.0, hybrid=True))):
        scene = fakefur_mi.load_dict({
            'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 6},
            'sensor': {'type': 'perspective', 'fov': 24,
                       'to_world': T().look_at(origin=[2.2, 0.5, 0.9],
                                               target=[0.1, 0.0, 0.1], up=[0, 1, 0]),
                       'film': {'type': 'hdrfilm', 'width': 400, 'height': 300}},
            'cow': {'type': 'obj', 'filename': cow, 'bsdf': bsdf},
            'key': {'type': 'directional', 'direction': [-1, -0.6, -0.5],
                    'irradiance': 0.3 * math.pi * 2},
            'ambient': {'type': 'constant', 'radiance': 0.3}})
        img = np.array(mi.render(scene, spp=spp))
        panels.append(label_image(tonemap(img), [text], height=24))
    write_png(os.path.join(OUT, 'spread.png'), hstack(panels))
    print('wrote spread.png')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--spp', type=int, default=64)
    ap.add_argument('--only', choices=['strips', 'scenes', 'comb', 'spread'])
    args = ap.parse_args()
    os.makedirs(OUT, exist_ok=True)
    import mitsuba as mi
    from fakefur_mi.scene import set_variant
    set_variant(None)
    if args.only in (None, 'strips'):
        make_strips(mi, args.spp)
    if args.only in (None, 'scenes'):
        make_scenes(args.spp)
    if args.only in (None, 'comb'):
        make_comb(mi, args.spp)
    if args.only in (None, 'spread'):
        make_spread(mi, args.spp)


if __name__ == '__main__':
    main()
