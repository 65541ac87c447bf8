"""How many explicit strands fit: grow, write, load and render a full coat on the Dachshund.

Each count runs in a fresh process so that its peak memory (max RSS) is its own.
Prints, per count: strands, grow / write / load / 16-spp render time, curve file
size, peak memory.

    .venv/bin/python benchmarks/strand_scale.py [--counts 1e6 4e6]
"""

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def one(count, tmp):
    sys.path.insert(0, ROOT)
    import drjit as dr
    import mitsuba as mi
    from fakefur_mi.scene import set_resolution, set_variant
    set_variant(None, quiet=True)
    from fakefur_mi.scenes import dachshund
    from fakefur_mi import strands as S
    mesh = mi.load_dict({'type': 'ply', 'filename': dachshund.MESH})
    density = count / float(dr.slice(mesh.surface_area()))
    st = S.grow(mesh, density, 0.3, 4e-4, 2e-4, seed=0)
    curve, tang = os.path.join(tmp, 'c.txt'), os.path.join(tmp, 't.npy')
    t0 = time.perf_counter()
    S.write(st, curve, tang)
    t_write = time.perf_counter() - t0
    fur = dachshund.make_scene('fig4', density=density)
    fur['dog']['bsdf'].pop('hair_area')
    fur['dog']['bsdf'].update(length=0.3, radius_base=4e-4, radius_tip=2e-4, hair_count=0)
    t0 = time.perf_counter()
    scene = mi.load_dict(S.strand_scene(fur, 'dog', curve, tang))
    t_load = time.perf_counter() - t0
    set_resolution(scene, (320, 160))
    dr.eval(mi.render(scene, spp=1))
    t0 = time.perf_counter()
    dr.eval(mi.render(scene, spp=16))
    t_render = time.perf_counter() - t0
    return dict(strands=len(st), grow_s=st.seconds, write_s=t_write, load_s=t_load,
                render16_s=t_render, file_mb=os.path.getsize(curve) / 1e6,
                peak_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--counts', type=float, nargs='+', default=[1e6, 4e6])
    ap.add_argument('--one', type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(one(int(args.one), tmp)))
        return
    print(f'machine: {platform.machine()}, {os.cpu_count()} cores; the Dachshund, hairs '
          f'0.3 long, radii 4e-4 / 2e-4; render 320x160')
    print(f'{"strands":>10} {"grow s":>7} {"write s":>8} {"load s":>7} {"16 spp s":>9} '
          f'{"file MB":>8} {"peak GB":>8}')
    for c in args.counts:
        out = subprocess.run([sys.executable, __file__, '--one', str(c)], capture_output=True,
                             text=True, check=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        print(f'{r["strands"]:10,d} {r["grow_s"]:7.2f} {r["write_s"]:8.1f} {r["load_s"]:7.1f} '
              f'{r["render16_s"]:9.2f} {r["file_mb"]:8.0f} {r["peak_gb"]:8.2f}')


if __name__ == '__main__':
    main()
