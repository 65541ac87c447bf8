"""The fur layer's cost on meshes of other resolutions than the Dachshund's.

The coat with the layer (``shell``) against the same coat without it (``path``), per
sample at equal spp, on meshes whose triangles are coarse or fine against the hair's
length: the cow of tests/data (5,804 triangles, no UVs, combed with ``tangent_space``
``comb``), the Dachshund as shipped (39,036) and the Dachshund with every triangle
split in four, once and twice (156,144 and 624,576: a fine scan's resolution). Each
mesh gets the same coat scaled to it (hairs 1 % of its bounding box's diagonal long,
D A_h 3, curved skin), a camera that frames it and the case study's lights, with
single scattering (``path`` depth 2) and with the default multiple scattering (depth 6,
as Figure 4). Render times: each configuration in a fresh process, alternating,
medians over the rounds (common.fresh_process_times).

    .venv/bin/python benchmarks/layer_meshes.py [--rounds 3] [--spp 16] [--res 320x200]
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np

from common import CASE_STUDY_LIGHTS, ROOT, fresh_process_times, machine, render_times, \
    set_up, write_report

MESHES = ('cow', 'Dachshund', 'Dachshund x4', 'Dachshund x16')
CONFIGS = ('coat, path', 'coat + layer, volpath')
SETUPS = ('single scattering, depth 2', 'multiple scattering, depth 6')


def subdivided(v, f, times):
    """Every triangle split in four (at its edges' midpoints), ``times`` times."""
    for _ in range(times):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = len(v) + inv.reshape(3, -1).T  # the midpoints of edges 01, 12, 20
        v = np.vstack([v, 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])])
        a, b, c = f.T
        ab, bc, ca = mid.T
        f = np.concatenate([np.stack(x, 1) for x in
                            ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return v, f


def mesh_file(name, workdir):
    """A PLY or OBJ of mesh ``name`` (one of MESHES)."""
    if name == 'cow':
        return os.path.join(ROOT, 'tests', 'data', 'cow.obj')
    dog = os.path.join(ROOT, 'scenes', 'meshes', 'dachshund.ply')
    if name == 'Dachshund':
        return dog
    import mitsuba as mi
    from fakefur_mi.comb import write_ply
    m = mi.load_dict({'type': 'ply', 'filename': dog})
    v = np.array(m.vertex_positions_buffer(), np.float64).reshape(-1, 3)
    f = np.array(m.faces_buffer(), np.int64).reshape(-1, 3)
    hair = np.array(m.attribute_buffer('vertex_hair'), np.float64).reshape(-1, 3)
    times = 1 if name.endswith('x4') else 2
    vs, fs = subdivided(v, f, times)
    # the hair at a midpoint: the mean of its edge's, renormalised
    hs, _ = subdivided(np.hstack([v, hair]), f, times)
    hs = hs[:, 3:] / np.linalg.norm(hs[:, 3:], axis=1, keepdims=True)
    normals = np.zeros_like(vs)
    fn = np.cross(vs[fs[:, 1]] - vs[fs[:, 0]], vs[fs[:, 2]] - vs[fs[:, 0]])
    for k in range(3):
        np.add.at(normals, fs[:, k], fn)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    path = os.path.join(workdir, f'dachshund_x{4 ** times}.ply')
    write_ply(path, vs, normals, hs, fs)
    return path


def scene(mi, name, path, layer, res, setup):
    """The furred mesh ``name`` at ``path``, framed, with or without the layer, in
    ``setup`` (one of SETUPS)."""
    multiple = setup.startswith('multiple')
    kind = 'obj' if path.endswith('.obj') else 'ply'
    m = mi.load_dict({'type': kind, 'filename': path})
    lo, hi = np.array(m.bbox().min), np.array(m.bbox().max)
    diag = float(np.linalg.norm(hi - lo))
    length = 0.01 * diag
    rb, rt = 2e-3 * length, 1e-3 * length
    coat = {'type': 'fakefur', 'length': length, 'radius_base': rb, 'radius_tip': rt,
            'density': 3.0 / (length * (rb + rt)), 'multiple_scattering': multiple,
            'curved': True, 'shell': layer}
    if name == 'cow':
        coat.update(tangent_space='comb', tangent=[-1.0, 0.0, 0.0], lift=20.0)
    else:
        coat.update(tangent_space='world',
                    tangent={'type': 'mesh_attribute', 'name': 'vertex_hair'})
    centre = 0.5 * (lo + hi)
    eye = centre + np.array([0.35, 0.25, 1.0]) * diag
    d = {'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 6 if multiple else 2},
         'sensor': {'type': 'perspective', 'fov': 40,
                    'to_world': mi.ScalarTransform4f().look_at(
                        origin=eye.tolist(), target=centre.tolist(), up=[0, 1, 0]),
                    'film': {'type': 'hdrfilm', 'width': res[0], 'height': res[1]}},
         'skin': {'type': kind, 'filename': path, 'bsdf': coat}}
    d.update(CASE_STUDY_LIGHTS)
    return d


def child(args):
    mi = set_up(args.variant)
    import fakefur_mi
    name, config, setup = args.child
    res = tuple(int(x) for x in args.res.split('x'))
    d = scene(mi, name, mesh_file(name, args.workdir), config.startswith('coat + layer'), res,
              setup)
    s = fakefur_mi.load_dict(d)
    print(json.dumps({str(n): t for n, t in render_times(mi, s, [args.spp]).items()}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--spp', type=int, default=16)
    ap.add_argument('--res', default='320x200')
    ap.add_argument('--variant', default='llvm_ad_rgb')
    ap.add_argument('--child', nargs=3, help=argparse.SUPPRESS)
    ap.add_argument('--workdir', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    mi = set_up(args.variant)
    with tempfile.TemporaryDirectory() as workdir:
        faces = {}
        for name in MESHES:
            path = mesh_file(name, workdir)
            m = mi.load_dict({'type': 'obj' if path.endswith('.obj') else 'ply',
                              'filename': path})
            edge = np.array(m.vertex_positions_buffer(), np.float64).reshape(-1, 3)
            f = np.array(m.faces_buffer(), np.int64).reshape(-1, 3)
            e = np.linalg.norm(edge[f[:, 1]] - edge[f[:, 0]], axis=1)
            diag = float(np.linalg.norm(np.array(m.bbox().max) - np.array(m.bbox().min)))
            faces[name] = (m.face_count(), float(np.median(e)) / (0.01 * diag))
        jobs = [(name, config, setup) for setup in SETUPS for name in MESHES
                for config in CONFIGS]
        times = fresh_process_times(
            jobs, lambda job: [sys.executable, os.path.abspath(__file__), '--child', *job,
                               '--spp', str(args.spp), '--res', args.res, '--variant',
                               args.variant, '--workdir', workdir], args.rounds)
    lines = ['# The fur layer\'s cost on meshes of other resolutions', '',
             f'Machine: {machine()}. Generated by `benchmarks/layer_meshes.py`: each mesh '
             f'with the same coat scaled to it (hairs 1 % of its bounding box\'s diagonal, '
             f'D A_h 3, curved skin), {args.res}, {args.spp} spp, `path` (the layer: '
             f'`volpath`); each configuration in a fresh process, alternating, medians of '
             f'{args.rounds} rounds. Target: the layer at most 2.5x the coat alone.', '']
    for setup in SETUPS:
        lines += [f'## {setup[0].upper() + setup[1:]}', '',
                  '| mesh | triangles | median edge / hair length | coat | coat + layer | '
                  'layer / coat |', '|---|---:|---:|---:|---:|---:|']
        for name in MESHES:
            t0, t1 = (times[(name, c, setup)][args.spp] for c in CONFIGS)
            n, ratio = faces[name]
            lines.append(f'| {name} | {n:,} | {ratio:.2f} | {1000 * t0:.0f} ms | '
                         f'{1000 * t1:.0f} ms | **{t1 / t0:.2f}x** |')
        lines.append('')
    write_report('layer_meshes.md', lines)


if __name__ == '__main__':
    main()
