"""Build the Dachshund mesh of the case study's scenes (scenes/meshes/dachshund.*).

No freely licensed Dachshund mesh is at hand, so this script makes one: a smooth
union of signed-distance primitives (a long low body, short legs, long snout,
drooping ears, a thin tail), meshed with marching cubes (scikit-image), then
Taubin-smoothed. The voxel size sets the triangle count (a few tens of
thousands), so no decimation is needed. It writes

- ``dachshund.ply``: binary PLY with positions, normals, UVs (u along the body,
  v around it) and a per-vertex hair direction ``hair_x, hair_y, hair_z`` in
  world space (Mitsuba reads it as the mesh attribute ``vertex_hair``);
- ``dachshund.obj``: the same mesh with normals and UVs (OBJ has no slot for the
  hair direction).

The dog stands on y = min, faces +x (nose at +x), is centred on the origin and
is about 29 units long, so that Table 1's observer at (1, 1, -45) sees it
side-on. The hair flows from the nose back over the head, along the back to the
tail, down the flanks and legs, down the ears, and out along the tail; it is
lifted out of the skin by ``HAIR_LIFT`` (about 20 degrees).

    python scenes/make_dachshund.py [--out scenes/meshes]

The output is a pure function of this file (and pinned numpy / scikit-image):
running it again reproduces the committed mesh byte for byte.
"""

import argparse
import os

import numpy as np

VOXEL = 0.019         # marching-cubes cell, in model units (before SCALE)
SCALE = 8.0           # model units -> scene units
SMOOTH_K = 0.07       # smooth-union blend radius
HAIR_LIFT = 0.2       # hair direction = normalize(flow in the skin + HAIR_LIFT * N)
TAUBIN = (0.5, -0.53, 12)

# -- signed distance primitives (numpy, points of shape (..., 3)) ---------------


def sd_round_cone(p, a, b, ra, rb):
    """Distance to a cone from sphere (a, ra) to sphere (b, rb), its ends rounded."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ba = b - a
    pa = p - a
    h = np.clip(np.sum(pa * ba, axis=-1) / np.dot(ba, ba), 0.0, 1.0)
    return np.linalg.norm(pa - h[..., None] * ba, axis=-1) - (ra + (rb - ra) * h)


def sd_ellipsoid(p, c, r, rot=None):
    """Approximate distance to an ellipsoid of radii r at c (rot: 3x3, local->world)."""
    q = p - np.asarray(c, float)
    if rot is not None:
        q = q @ rot  # world -> local
    r = np.asarray(r, float)
    k0 = np.linalg.norm(q / r, axis=-1)
    k1 = np.linalg.norm(q / (r * r), axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def smooth_union(d1, d2, k):
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 + (d1 - d2) * h - k * h * (1.0 - h)


def rot_x(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# -- the dog: parts, each a distance function and a hair flow ---------------------

# Front legs: (x, z) of the shoulder; hind legs: (x, z) of the hip.
FRONT_LEGS = [(0.66, 0.135), (0.66, -0.135)]
HIND_LEGS = [(-0.80, 0.14), (-0.80, -0.14)]
TAIL = [(-1.10, 0.68), (-1.42, 0.80), (-1.74, 0.86)]


def parts():
    """[(name, sdf(p), flow(p, n))]: the body parts and the world-space hair flow
    each would give (before projection into the skin).

    A standard Dachshund: a long back (withers to croup about 2.5 times the height
    at the withers), short legs, a deep chest that reaches below the elbows with
    the keel of the breastbone standing out in front, a tucked-up belly, muscled
    thighs, a long head with a slight stop between skull and muzzle, long
    drooping ears and a tail that tapers from a thick root.
    """
    out = []

    def down_flow(n, back=-1.0, down=0.9):
        # along the body to the tail, turning down over the flanks and belly
        d = np.clip(1.0 - n[..., 1], 0.0, 2.0)
        return np.stack([back * np.ones_like(d), -down * d, np.zeros_like(d)], axis=-1)

    def torso(p):
        back = sd_round_cone(p, (-0.92, 0.63, 0.0), (0.72, 0.66, 0.0), 0.225, 0.235)
        chest = sd_ellipsoid(p, (0.48, 0.53, 0.0), (0.40, 0.255, 0.23))
        keel = sd_ellipsoid(p, (0.80, 0.49, 0.0), (0.13, 0.17, 0.11))
        tuck = sd_round_cone(p, (-0.55, 0.60, 0.0), (0.20, 0.49, 0.0), 0.15, 0.205)
        d = smooth_union(back, chest, 0.14)
        d = smooth_union(d, keel, 0.08)
        return smooth_union(d, tuck, 0.10)

    out.append(('torso', torso, lambda p, n: down_flow(n)))

    def neck(p):
        return sd_round_cone(p, (0.80, 0.70, 0.0), (1.10, 0.97, 0.0), 0.185, 0.125)

    def neck_flow(p, n):
        axis = np.array([-0.30, -0.27, 0.0])
        return np.broadcast_to(axis / np.linalg.norm(axis), p.shape) + down_flow(n, 0.0, 0.5)

    out.append(('neck', neck, neck_flow))

    def head(p):
        skull = sd_ellipsoid(p, (1.20, 1.04, 0.0), (0.18, 0.135, 0.125))
        brow = sd_ellipsoid(p, (1.33, 1.04, 0.0), (0.07, 0.06, 0.085))
        muzzle = sd_round_cone(p, (1.37, 0.975, 0.0), (1.71, 0.925, 0.0), 0.082, 0.048)
        nose = sd_ellipsoid(p, (1.735, 0.935, 0.0), (0.04, 0.035, 0.04))
        jaw = sd_round_cone(p, (1.24, 0.93, 0.0), (1.62, 0.88, 0.0), 0.075, 0.035)
        d = smooth_union(skull, brow, 0.04)
        d = smooth_union(d, muzzle, 0.035)   # a small radius keeps the stop
        d = smooth_union(d, nose, 0.02)
        return smooth_union(d, jaw, 0.05)

    def head_flow(p, n):
        # from the nose back over the head, down the cheeks
        side = np.clip(np.abs(n[..., 2]), 0, 1)
        return np.stack([-np.ones_like(side), 0.15 - 0.6 * side - 0.4 * (n[..., 1] < 0),
                         np.zeros_like(side)], axis=-1)

    out.append(('head', head, head_flow))

    for sign in (1.0, -1.0):
        rot = rot_x(sign * 0.18) @ rot_z(-0.22)

        def ear(p, sign=sign, rot=rot):
            return sd_ellipsoid(p, (1.13, 0.86, sign * 0.148), (0.095, 0.215, 0.024), rot)

        def ear_flow(p, n):
            return np.broadcast_to(np.array([-0.22, -1.0, 0.0]), p.shape)

        out.append((f'ear{"L" if sign > 0 else "R"}', ear, ear_flow))

    def leg_flow(p, n):
        return np.broadcast_to(np.array([-0.15, -1.0, 0.0]), p.shape)

    for i, (x, z) in enumerate(FRONT_LEGS):
        def front_leg(p, x=x, z=z):
            upper = sd_round_cone(p, (x, 0.44, z), (x + 0.03, 0.26, z * 1.03), 0.095, 0.072)
            fore = sd_round_cone(p, (x + 0.03, 0.26, z * 1.03), (x + 0.07, 0.075, z * 1.08),
                                 0.066, 0.055)
            paw = sd_ellipsoid(p, (x + 0.11, 0.04, z * 1.1), (0.092, 0.042, 0.066))
            return smooth_union(smooth_union(upper, fore, 0.04), paw, 0.04)

        out.append((f'leg{i}', front_leg, leg_flow))

    for i, (x, z) in enumerate(HIND_LEGS):
        def hind_leg(p, x=x, z=z):
            thigh = sd_ellipsoid(p, (x, 0.48, z), (0.19, 0.19, 0.095), rot_z(0.5))
            shin = sd_round_cone(p, (x - 0.02, 0.36, z), (x - 0.13, 0.18, z), 0.085, 0.052)
            hock = sd_round_cone(p, (x - 0.13, 0.18, z), (x - 0.09, 0.07, z), 0.05, 0.048)
            paw = sd_ellipsoid(p, (x - 0.04, 0.04, z), (0.085, 0.04, 0.062))
            d = smooth_union(thigh, shin, 0.06)
            return smooth_union(smooth_union(d, hock, 0.03), paw, 0.035)

        out.append((f'leg{i + 2}', hind_leg, leg_flow))

    def tail(p):
        d = sd_round_cone(p, (*TAIL[0], 0.0), (*TAIL[1], 0.0), 0.07, 0.042)
        return smooth_union(d, sd_round_cone(p, (*TAIL[1], 0.0), (*TAIL[2], 0.0), 0.042,
                                             0.014), 0.02)

    def tail_flow(p, n):
        a, b = np.array([*TAIL[0], 0.0]), np.array([*TAIL[2], 0.0])
        return np.broadcast_to((b - a) / np.linalg.norm(b - a), p.shape)

    out.append(('tail', tail, tail_flow))
    return out


def dog_sdf(p, parts_list):
    d = None
    for name, f, _ in parts_list:
        di = f(p)
        k = {'ear': 0.035, 'head': 0.12}.get(name.rstrip('LR'), SMOOTH_K)
        d = di if d is None else smooth_union(d, di, k)
    return d


# -- meshing ----------------------------------------------------------------------

def weld(verts, faces):
    """Merge duplicate vertices (marching cubes emits exact duplicates)."""
    key = np.round(verts / (VOXEL * 1e-4)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    faces = inverse.ravel()[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & \
        (faces[:, 0] != faces[:, 2])
    return verts[first], faces[keep]


def signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return np.sum(a * np.cross(b, c)) / 6.0


def vertex_normals(v, f):
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # area-weighted
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def taubin(v, f, lam, mu, iters):
    """Taubin's shrink-free smoothing with the uniform Laplacian."""
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    deg = np.bincount(edges.ravel(), minlength=len(v)).astype(np.float64)
    for _ in range(iters):
        for w in (lam, mu):
            acc = np.zeros_like(v)
            np.add.at(acc, edges[:, 0], v[edges[:, 1]])
            np.add.at(acc, edges[:, 1], v[edges[:, 0]])
            v = v + w * (acc / deg[:, None] - v)
    return v


def hair_directions(v, n, parts_list):
    """World-space hair direction per vertex: the nearest parts' flows, blended,
    projected into the skin and lifted out of it by HAIR_LIFT."""
    d = np.stack([f(v) for _, f, _ in parts_list])           # (parts, verts)
    w = np.exp(-(d - d.min(axis=0)) / 0.03)
    w /= w.sum(axis=0)
    flow = np.zeros_like(v)
    for i, (_, _, fl) in enumerate(parts_list):
        fi = np.asarray(fl(v, n), dtype=np.float64)
        fi = fi / np.maximum(np.linalg.norm(fi, axis=-1, keepdims=True), 1e-12)
        flow += w[i][:, None] * fi
    t = flow - np.sum(flow * n, axis=1, keepdims=True) * n
    tn = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.where(tn > 1e-6, t / np.maximum(tn, 1e-12), np.cross(n, [0.0, 0.0, 1.0]))
    h = t + HAIR_LIFT * n
    return h / np.linalg.norm(h, axis=1, keepdims=True)


def uv_coordinates(v):
    """u along the body (tail 0 -> nose 1), v around the body axis."""
    lo, hi = v[:, 0].min(), v[:, 0].max()
    u = (v[:, 0] - lo) / (hi - lo)
    cy = 0.5 * (v[:, 1].min() + v[:, 1].max())
    a = np.arctan2(v[:, 2], v[:, 1] - cy)
    return u, (a + np.pi) / (2 * np.pi)


def build():
    from skimage.measure import marching_cubes
    parts_list = parts()
    lo = np.array([-1.88, -0.04, -0.36])
    hi = np.array([1.82, 1.22, 0.36])
    shape = np.ceil((hi - lo) / VOXEL).astype(int) + 1
    axes = [lo[i] + VOXEL * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1)
    field = dog_sdf(grid, parts_list).astype(np.float64)
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(VOXEL,) * 3,
                                        allow_degenerate=False)
    verts = verts + lo
    verts, faces = weld(verts, faces.astype(np.int64))
    if signed_volume(verts, faces) < 0:  # wind the triangles outward
        faces = faces[:, ::-1]
    verts = taubin(verts, faces, *TAUBIN)
    normals = vertex_normals(verts, faces)
    hair = hair_directions(verts, normals, parts_list)
    u, vv = uv_coordinates(verts)
    # centre on the origin (feet on y = min) and scale to scene units
    centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
    verts = (verts - centre) * SCALE
    return verts, normals, np.stack([u, vv], axis=1), hair, faces


def write_ply(path, v, n, uv, hair, f):
    from fakefur_mi.comb import write_ply as write_mesh_ply
    write_mesh_ply(path, v, n, hair, f, uv, comment='made by scenes/make_dachshund.py')


def write_obj(path, v, n, uv, f):
    with open(path, 'w') as fh:
        fh.write('# Dachshund, made by scenes/make_dachshund.py\n')
        fh.write(''.join('v %.5f %.5f %.5f\n' % tuple(p) for p in v))
        fh.write(''.join('vt %.5f %.5f\n' % tuple(t) for t in uv))
        fh.write(''.join('vn %.4f %.4f %.4f\n' % tuple(m) for m in n))
        fh.write(''.join('f %d/%d/%d %d/%d/%d %d/%d/%d\n' % (a, a, a, b, b, b, c, c, c)
                         for a, b, c in f + 1))


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--out', default=os.path.join(here, 'meshes'))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    v, n, uv, hair, f = build()
    write_ply(os.path.join(args.out, 'dachshund.ply'), v, n, uv, hair, f)
    write_obj(os.path.join(args.out, 'dachshund.obj'), v, n, uv, f)
    size = v.max(axis=0) - v.min(axis=0)
    print(f'dachshund: {len(v)} vertices, {len(f)} triangles, size '
          f'{size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} -> {args.out}')


if __name__ == '__main__':
    main()
