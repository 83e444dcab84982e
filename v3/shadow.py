"""The cube's shadow on the table (Shadow): the bottom square swept by an offset d, its edges
and derivatives, its blurred coverage of the pixels beside the cube, and the coverages of
many trial offsets at once for the shadow search (Shadow.outline_coverages, compiled:
_shadow_cov_nb).
"""
import math

import numpy as np
from numba import njit

from v3.geometry import MIN_EDGE_PX, corners_px, edge_lines, hull_order
from v3.profile import _PHI_LIM, TAU_EXACT, _knot, blur_cdf, edge_coverages, profile_table


class Shadow:
    """The cube's shadow on the table, seen around the cube: the bottom square swept by an
    offset d (m, table plane), the convex hull of B_k and B_k + d. Under a point light L
    the top corners fall at B_k + 2h (B_k - L) / (L_z - 2h): the same offset for all four
    up to a magnification of 2h / (L_z - 2h) (~5 %, under 1 px at the shadow's far side,
    which is mostly outside the fitted band anyway), so two parameters describe the shadow
    where it touches the silhouette: the direction and length of d. Its edges, their
    derivatives w.r.t. (x, y, yaw, d_x, d_y) (zero for the pose, see below), and the same
    blurred coverage as the cube's."""

    def __init__(self, cam, pose, d):
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]                                            # bottom corners, on the table
        off = np.array([cam.s_bot * d[0], -cam.s_bot * d[1]])
        q = np.concatenate([b, b + off])
        dq = np.zeros((8, 2, 5))
        # no derivative w.r.t. the pose: the shadow's visible outline is the shadow map's
        # (texels of ~2 px here, so a staircase), its position says nothing exact about
        # the cube's; the pose moves it, but only the cube's own edges move the pose
        dq[4:, 0, 3] = cam.s_bot                               # u = c + s X
        dq[4:, 1, 4] = -cam.s_bot                              # v = c - s Y
        h = hull_order(q)
        ends = np.roll(h, -1)
        keep = ((q[ends] - q[h]) ** 2).sum(1) >= MIN_EDGE_PX ** 2
        h, ends = h[keep], ends[keep]
        inside = np.broadcast_to(q.mean(0), (len(h), 2))
        self.K, self.nabs = edge_lines(q[h], q[ends], dq[h], dq[ends], inside)
        self.d = np.array(d, np.float64)

    @staticmethod
    def outline_coverage(cam, pose, d, pix_t, tau):
        """The coverage alone (N,), without building the derivatives: the shadow search's
        many trial offsets need nothing else."""
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]
        q = np.concatenate([b, b + np.array([cam.s_bot * d[0], -cam.s_bot * d[1]])])
        h = hull_order(q)
        a, e = q[h], q[np.roll(h, -1)] - q[h]
        L = np.hypot(e[:, 0], e[:, 1])
        keep = L >= MIN_EDGE_PX
        a, e, L = a[keep], e[keep], L[keep]
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / L[:, None]
        inside = q.mean(0)
        n *= np.where(((inside - a) * n).sum(1) > 0, -1.0, 1.0)[:, None]   # inside: negative
        D = n @ pix_t[:2] - (n * a).sum(1)[:, None]
        k = np.argmax(D, axis=0)
        G, _, _ = blur_cdf(-D[k, np.arange(D.shape[1])],
                           profile_table(np.abs(n), 1.0)[k], tau, False)
        return G

    @staticmethod
    def outline_coverages(cam, pose, offsets, pix_t, tau):
        """outline_coverage for several offsets at once (T, N), without a hull per trial:
        the square B swept by o is the Minkowski sum B + [0, o], whose edge lines are B's
        own (each moved out by max(0, n . o), the support function of the segment) and two
        parallel to o through B's extreme corners across it. These are the hull's edges
        (one line twice when o is parallel to a side), so the largest signed distance, and
        with it the coverage, is outline_coverage's up to rounding."""
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]                                            # bottom corners, on the table
        e = np.roll(b, -1, axis=0) - b
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
        n *= np.where(((b.mean(0) - b) * n).sum(1) > 0, -1.0, 1.0)[:, None]   # outward
        o = np.array([[cam.s_bot * d[0], -cam.s_bot * d[1]] for d in offsets])  # (T, 2)
        T, npx = len(o), pix_t.shape[1]
        m = np.stack([-o[:, 1], o[:, 0]], axis=1) / np.hypot(o[:, 0], o[:, 1])[:, None]
        m = np.concatenate([m, -m], axis=1).reshape(T, 2, 2)   # both sides of the sweep
        nn = np.concatenate([np.broadcast_to(n, (T, 4, 2)), m], axis=1)     # (T, 6, 2)
        cc = np.concatenate([(n * b).sum(1)[None] + np.maximum(o @ n.T, 0.0),
                             (m @ b.T).max(2)], axis=1)                          # (T, 6)
        # only pixels the blurred profile reaches need the profile: beyond the square's
        # half support (<= 1/sqrt 2 px) plus _PHI_LIM blur widths the coverage is 0 or 1
        # (where blur_cdf's sum of quadratics gives it to ~1e-13)
        G = np.empty((T, npx))
        _shadow_cov_nb(np.ascontiguousarray(nn), np.ascontiguousarray(cc),
                       np.ascontiguousarray(pix_t[:2]), float(tau),
                       0.75 + _PHI_LIM * math.sqrt(tau), G)
        return G

    def coverage(self, pix_t, pix_size, tau, d_tau, derivs=True):
        """Coverage (N,) of the shadow polygon and its derivatives (N, 5 [+1 for tau]) w.r.t.
        (x, y, yaw, d_x, d_y [, tau]): as for the cube, the edge with the largest signed
        distance decides."""
        G, dG = edge_coverages(self.K, [np.arange(len(self.K))], profile_table(self.nabs, pix_size),
                               pix_t, tau, derivs, d_tau)
        return G[0], (dG[:, 0] if derivs else None)


@njit(cache=True)
def _shadow_cov_nb(nn, cc, pix, tau, reach, out):
    """outline_coverages' inner loop: per trial and pixel the edge of largest signed
    distance, its profile constants (profile_table at pix_size 1) and the blurred coverage
    (the box profile at tau <= TAU_EXACT), 0 or 1 beyond `reach`."""
    sig = math.sqrt(tau)
    T, E = cc.shape
    # per pixel, the last coverage computed for each edge line: trials whose deciding line
    # is the same one (a side of the square the offset does not move, identical normal and
    # constant) have the same coverage, taken from there instead of 4 more knots
    memo_n0 = np.empty(E)
    memo_n1 = np.empty(E)
    memo_c = np.empty(E)
    memo_g = np.empty(E)
    for i in range(pix.shape[1]):
        u, v = pix[0, i], pix[1, i]
        memo_c[:] = np.nan                          # nothing remembered (NaN equals nothing)
        for t in range(T):
            best, j = nn[t, 0, 0] * u + nn[t, 0, 1] * v - cc[t, 0], 0
            for e in range(1, E):
                d = nn[t, e, 0] * u + nn[t, e, 1] * v - cc[t, e]
                if d > best:
                    best, j = d, e
            z = -best
            if abs(z) >= reach:
                out[t, i] = 1.0 if z > 0 else 0.0
                continue
            if (memo_c[j] == cc[t, j] and memo_n0[j] == nn[t, j, 0]
                    and memo_n1[j] == nn[t, j, 1]):
                out[t, i] = memo_g[j]
                continue
            nu, nv = abs(nn[t, j, 0]), abs(nn[t, j, 1])
            A = max(max(nu, nv), 1e-9)
            B = max(min(nu, nv), 1e-6)
            half, invA, invAB = 0.5 * (A + B), 1.0 / A, 1.0 / (A * B)
            if tau <= TAU_EXACT:
                w = max(half - abs(z), 0.0)
                g = 0.5 * w * w * invAB if w < B else (w - 0.5 * B) * invA
                out[t, i] = g if z <= 0 else 1.0 - g
            else:
                q0 = _knot(z + half, tau, sig)[0]
                q1 = _knot(z + (half - B), tau, sig)[0]
                q2 = _knot(z - (half - B), tau, sig)[0]
                q3 = _knot(z - half, tau, sig)[0]
                out[t, i] = invAB * ((q0 - q1) - (q2 - q3))
            memo_n0[j], memo_n1[j] = nn[t, j, 0], nn[t, j, 1]
            memo_c[j], memo_g[j] = cc[t, j], out[t, i]
