"""MODEL.md's opacity alpha(E) against the coverage of explicit strands on a flat patch.

For several densities and hair directions, the fraction of parallel rays from
view angle theta (0 to 85 degrees) that meet a strand before the skin, measured
on a 40 x 40 patch of strands (fakefur_mi.strands), against alpha(E) of MODEL.md
(solid) and alpha with the round end caps of Mitsuba's curves added (dashed).
Writes benchmarks/results/opacity.png and prints the table.

    .venv/bin/python benchmarks/validation/opacity.py
"""

import math
import os
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # benchmarks/
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(HERE)), 'tests'))  # measure.py

CASES = [(40.0, (1, 1, 3)), (250.0, (1, 1, 3)), (120.0, (1, 0, 0.3)), (250.0, (0, 1, 0.6))]
LENGTH, RB, RT = 1.0, 0.003, 0.003
PHI = 90.0


def model_alpha(v, t, density, area):
    x = density * area * np.linalg.norm(np.cross(v, t)) / v[2]
    return 1 - math.exp(-x), x


def main():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import mitsuba as mi
    from fakefur_mi.scene import set_variant
    set_variant(None)
    from fakefur_mi import strands as S
    import measure
    patch = {'type': 'rectangle', 'to_world': mi.ScalarTransform4f().scale(20.0)}
    thetas = np.arange(0, 86, 5)
    fine = np.linspace(0, 85, 200)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    print(f'{"D":>6} {"T":>12} {"theta":>5} {"measured":>9} {"+-":>7} {"alpha":>7} '
          f'{"alpha+caps":>10}')
    with tempfile.TemporaryDirectory() as tmp:
        for k, (density, tangent) in enumerate(CASES):
            st = S.grow(mi.load_dict(patch), density, LENGTH, RB, RT, seed=k, tangent=tangent)
            S.write(st, os.path.join(tmp, 'c.txt'), os.path.join(tmp, 't.npy'))
            scene = mi.load_dict({'type': 'scene', 'skin': patch,
                                  'fur': {'type': 'linearcurve',
                                          'filename': os.path.join(tmp, 'c.txt')}})
            t = np.array(tangent, float) / np.linalg.norm(tangent)
            caps = math.pi * (RB ** 2 + RT ** 2) / 2

            def view(theta):
                th, ph = math.radians(theta), math.radians(PHI)
                return np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph),
                                 math.cos(th)])

            curve = [model_alpha(view(th), t, density, st.hair_area)[0] for th in fine]
            capped = [1 - math.exp(-(model_alpha(view(th), t, density, st.hair_area)[1]
                                     + density * caps / view(th)[2])) for th in fine]
            meas = []
            for th in thetas:
                f, se = measure.measured_coverage(scene, view(th), 8.0, 200000, seed=int(th))
                a, x = model_alpha(view(th), t, density, st.hair_area)
                ac = 1 - math.exp(-(x + density * caps / view(th)[2]))
                meas.append((f, se))
                print(f'{density:6g} {str(tangent):>12} {th:5d} {f:9.4f} {se:7.4f} {a:7.4f} '
                      f'{ac:10.4f}')
            label = f'D A_h = {density * st.hair_area:.2f}, T = {tangent}'
            line, = ax.plot(fine, curve, '-', lw=1.2, label=label)
            ax.plot(fine, capped, '--', lw=0.8, color=line.get_color())
            ax.errorbar(thetas, [m[0] for m in meas], yerr=[2 * m[1] for m in meas], fmt='o',
                        ms=3.5, color=line.get_color(), capsize=2)
    ax.set_xlabel('view angle from the normal [degrees] (azimuth 90)')
    ax.set_ylabel('fraction of the skin hidden')
    ax.set_title('alpha(E) of MODEL.md (lines) vs rays meeting explicit strands (points, 2 sigma)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='upper left')
    fig.tight_layout()
    from common import RESULTS
    os.makedirs(RESULTS, exist_ok=True)
    fig.savefig(os.path.join(RESULTS, 'opacity.png'), dpi=110)
    print('wrote benchmarks/results/opacity.png')


if __name__ == '__main__':
    main()
