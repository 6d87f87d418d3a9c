"""How precisely the box's place can be read from the student's two 64 x 64 views, at best.

    python3 tools/silhouette_bound.py [--boxes 4000] [--samples 1 2 4]

The box of ../shared/SPEC.md (0.08 x 0.03 x 0.06 m, upside down, yaw in [-pi/4, pi/4], x in [0.2, 0.6],
y in [-0.25, 0.25]) seen by the two cameras (at (1.25, +-0.3, 0.3), looking at the origin, 60 degrees
over 64 rows). Per view its silhouette is sampled at pixel centres (1 sample per pixel: what the
renderer does) or at s x s points per pixel (coverage, as a camera's pixel integrates), and reduced
to three numbers: the centroid's column and row and the area. A quadratic fit of x and y on those six
numbers (on three quarters of the boxes), tested on the rest, gives the error of that simple
estimator: an upper bound on how much of the student's reaching error the images' resolution
forces. Needs numpy only.
"""
import argparse
import itertools

import numpy as np

SIZE = 64
FOCAL = 0.5 * SIZE / np.tan(np.radians(30.0))
HALF = np.array([0.04, 0.015, 0.03])
CORNERS = np.array(list(itertools.product([-1, 1], repeat=3))) * HALF


def camera(pos):
    pos = np.array(pos, float)
    fwd = -pos / np.linalg.norm(pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return pos, fwd, right, np.cross(right, fwd)


CAMERAS = [camera((1.25, 0.3, 0.3)), camera((1.25, -0.3, 0.3))]


def hull(points):
    """Convex hull, counter-clockwise in (column, row) (monotone chain)."""
    pts = sorted(map(tuple, points))

    def chain(seq):
        out = []
        for q in seq:
            while len(out) >= 2 and (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0]) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(chain(pts) + chain(reversed(pts)))


def coverage(poly, cols, rows, samples):
    """Fraction of each pixel (cols, rows: its corner) inside the convex polygon."""
    cov = np.zeros(cols.shape)
    for a, b in itertools.product((np.arange(samples) + 0.5) / samples, repeat=2):
        x, y = cols + a, rows + b
        inside = np.ones(cols.shape, bool)
        for p, q in zip(poly, np.roll(poly, -1, axis=0)):
            inside &= (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]) >= 0
        cov += inside
    return cov / samples**2


def features(x, y, yaw, samples):
    c, s = np.cos(yaw), np.sin(yaw)
    world = CORNERS @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [x, y, 0.025]
    out = []
    for pos, fwd, right, up in CAMERAS:
        d = world - pos
        z = d @ fwd
        u = 0.5 * SIZE + FOCAL * (d @ right) / z
        v = 0.5 * SIZE - FOCAL * (d @ up) / z
        cols, rows = np.meshgrid(np.arange(int(u.min()) - 1, int(u.max()) + 2), np.arange(int(v.min()) - 1, int(v.max()) + 2))
        cov = coverage(hull(np.c_[u, v]), cols, rows, samples)
        area = cov.sum()
        out += [(cov * (cols + 0.5)).sum() / area, (cov * (rows + 0.5)).sum() / area, area]
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--boxes", type=int, default=4000)
    p.add_argument("--samples", type=int, nargs="+", default=[1, 2, 4], help="samples per pixel along each axis")
    a = p.parse_args()
    rng = np.random.default_rng(0)
    boxes = np.c_[rng.uniform(0.2, 0.6, a.boxes), rng.uniform(-0.25, 0.25, a.boxes), rng.uniform(-np.pi / 4, np.pi / 4, a.boxes)]
    train = slice(0, 3 * a.boxes // 4)
    test = slice(3 * a.boxes // 4, a.boxes)
    for samples in a.samples:
        f = np.array([features(*b, samples) for b in boxes])
        f = (f - f.mean(0)) / f.std(0)
        design = np.c_[np.ones(len(f)), f, np.einsum("ni,nj->nij", f, f).reshape(len(f), -1)]
        errs = []
        for axis in (0, 1):
            coef = np.linalg.lstsq(design[train], boxes[train, axis], rcond=None)[0]
            errs.append(100 * (design[test] @ coef - boxes[test, axis]).std())
        print(f"{samples} x {samples} samples per pixel: error sd along x {errs[0]:.2f} cm, along y {errs[1]:.2f} cm")


if __name__ == "__main__":
    main()
