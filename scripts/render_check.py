"""Do the shipped scenes and every option render as they did? A refactor's check.

Renders each shipped scene and each option beyond Goldman (single scattering, the fur
layer, curved skin, the hybrid, strands) small, at a few samples and a fixed seed, in
each variant the README lists that this machine has (CUDA ones where there is a GPU),
and either saves the images (``--save DIR``) or compares them with saved ones
(``--compare DIR``): per case the largest absolute difference, and the largest as a
share of the image's mean. Bit-identical is 0; a change of float32 round-off shows as a
share of about 1e-6. Exit status 1 where a case differs by more than ``--tol`` (that
share), or cannot render.

    .venv/bin/python scripts/render_check.py --save /tmp/before
    (change the code)
    .venv/bin/python scripts/render_check.py --compare /tmp/before
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = ['dachshund_fig4.xml', 'dachshund_fig5.xml', 'dachshund_fig6.xml',
           'dachshund_backlit.xml', 'dachshund_closeup.xml', 'fit_sphere.xml']
# (name, what, variants): what is a shipped scene with defines, or a Python case below
CASES = ([(s.removesuffix('.xml'), (s, {}), ('llvm_ad_rgb',)) for s in SHIPPED] + [
    ('fig4_single', ('dachshund_fig4.xml', {}), ('llvm_ad_rgb',)),
    ('fig4_scalar', ('dachshund_fig4.xml', {}), ('scalar_rgb',)),
    ('closeup_scalar', ('dachshund_closeup.xml', {}), ('scalar_rgb',)),
    ('fig4_spectral', ('dachshund_fig4.xml', {}), ('llvm_ad_spectral',)),
    ('fig4_mono', ('dachshund_fig4.xml', {}), ('llvm_ad_mono',)),
    ('closeup_cuda', ('dachshund_closeup.xml', {}), ('cuda_ad_rgb',)),
    ('sphere_layer', 'sphere_layer', ('llvm_ad_rgb',)),
    ('sphere_hybrid', 'sphere_hybrid', ('llvm_ad_rgb',)),
    ('sphere_strands', 'sphere_strands', ('llvm_ad_rgb',)),
])
RES = {'scalar_rgb': (12, 8)}
SPP = 4


def sphere(mi, **bsdf):
    """A furred unit sphere seen from -y at 3 radii (a coat with hair geometry)."""
    coat = {'type': 'fakefur', 'density': 41700.0, 'length': 0.08, 'radius_base': 1e-4,
            'radius_tip': 5e-5, 'tangent': [1, 1, 3], 'multiple_scattering': False}
    coat.update(bsdf)
    return {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 3},
            'sensor': {'type': 'perspective', 'fov': 45,
                       'to_world': mi.ScalarTransform4f().look_at(
                           origin=[0, -3, 0], target=[0, 0, 0], up=[0, 0, 1]),
                       'film': {'type': 'hdrfilm', 'width': 48, 'height': 48}},
            'ball': {'type': 'sphere', 'bsdf': coat},
            'key': {'type': 'directional', 'direction': [1, 1, -1], 'irradiance': 1.0},
            'ambient': {'type': 'constant', 'radiance': 0.3}}


def python_case(mi, name, workdir):
    """The loaded scene of a Python case."""
    import fakefur_mi
    if name == 'sphere_layer':
        return fakefur_mi.load_dict(sphere(mi, shell=True, curved=True,
                                           multiple_scattering=True))
    if name == 'sphere_hybrid':
        from fakefur_mi import hybrid as H
        d, _ = H.hybrid_scene(sphere(mi), 'ball', workdir, tangent=(1, 1, 3))
        return mi.load_dict(d)
    from fakefur_mi import strands
    mesh = mi.load_dict({'type': 'sphere'})
    grown = strands.grow(mesh, 41700.0 * 0.05, 0.08, 1e-4, 5e-5, seed=0,
                         tangent=(1, 1, 3))
    curve, tangents = os.path.join(workdir, 'c.txt'), os.path.join(workdir, 't.npy')
    strands.write(grown, curve, tangents)
    d = sphere(mi)
    d['ball_strands'] = strands.strands_shape(d['ball']['bsdf'], curve, tangents)
    return mi.load_dict(d)


def render_one(name, what, variant, out):
    """Render one case in this process (a fresh one per case) and save it as .npy."""
    import drjit as dr
    import mitsuba as mi
    mi.set_variant(variant)
    from fakefur_mi.scene import prepared_scene, shipped_scene
    with tempfile.TemporaryDirectory() as workdir:
        if isinstance(what, str):
            scene = python_case(mi, what, workdir)
        else:
            path, defines = what
            path = shipped_scene(path)
            if name == 'fig4_single':
                path = _single(path, workdir)
            scene, _ = prepared_scene(path, defines, res=RES.get(variant, (48, 32)))
        img = mi.render(scene, spp=SPP, seed=0)
        dr.eval(img)
        np.save(out, np.array(img, dtype=np.float32))


def _single(path, workdir):
    """A copy of a shipped XML scene with multiple_scattering false on its coat."""
    text = open(path).read().replace(
        '<bsdf type="fakefur">',
        '<bsdf type="fakefur">\n<boolean name="multiple_scattering" value="false"/>', 1)
    text = text.replace('filename" value="meshes/',
                        f'filename" value="{os.path.dirname(path)}/meshes/')
    out = os.path.join(workdir, 'single.xml')
    with open(out, 'w') as fh:
        fh.write(text)
    return out


def available(variant):
    code = ('import sys, drjit as dr, mitsuba as mi; v = sys.argv[1];'
            'ok = v in mi.variants() and (not v.startswith("cuda") or '
            'dr.has_backend(dr.JitBackend.CUDA)); print(int(ok))')
    return subprocess.run([sys.executable, '-c', code, variant], capture_output=True,
                          text=True).stdout.strip() == '1'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument('--save', metavar='DIR')
    group.add_argument('--compare', metavar='DIR')
    ap.add_argument('--tol', type=float, default=1e-5,
                    help='largest difference allowed, as a share of the mean (1e-5)')
    ap.add_argument('--child', nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        name, variant, out = args.child
        what = next(w for n, w, _ in CASES if n == name)
        render_one(name, what, variant, out)
        return 0
    folder = args.save or args.compare
    if folder is None:
        ap.error('give --save DIR or --compare DIR')
    os.makedirs(folder, exist_ok=True)
    status = 0
    for name, _, variants in CASES:
        for variant in variants:
            if not available(variant):
                print(f'{name:18s} {variant:18s} skipped (not on this machine)')
                continue
            ref = os.path.join(folder, f'{name}_{variant}.npy')
            if args.compare and not os.path.isfile(ref):
                print(f'{name:18s} {variant:18s} FAILED: no saved image {ref} to compare with')
                status = 1
                continue
            out = ref if args.save else os.path.join(tempfile.mkdtemp(), 'img.npy')
            run = subprocess.run([sys.executable, __file__, '--child', name, variant, out],
                                 capture_output=True, text=True)
            if run.returncode:
                print(f'{name:18s} {variant:18s} FAILED: '
                      + (run.stderr.strip().splitlines() or ['?'])[-1])
                status = 1
                continue
            if args.save:
                print(f'{name:18s} {variant:18s} saved')
                continue
            a, b = np.load(ref), np.load(out)
            diff = float(np.max(np.abs(a - b)))
            share = diff / max(float(np.mean(np.abs(a))), 1e-30)
            same = 'bit-identical' if diff == 0 else f'max |diff| {diff:.3g} ({share:.2g} of mean)'
            print(f'{name:18s} {variant:18s} {same}')
            if share > args.tol:
                status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
