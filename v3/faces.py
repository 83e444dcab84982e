"""The face model: the colour field each visible face of the cube carries in v3's colour
model (FACE_MODELS, chosen by V3Settings.face_model), as extra linear colour columns: each a
face's coverage times a basis function of the pixel (face_columns), and the ridge that keeps
a face too small to tell a slope from an edge on its base colour (face_ridge).
v3.gauss_newton builds and solves them with the rest of the colour model (docs/v3.md, "The
face model").
"""
import numpy as np

from common import UserError


# The base design (the "flat" model) gives the table and the top face a plane across the
# window (Window.grad) and each wall one colour. A face model adds (face, basis) columns;
# faces 0 table, 1 top, 2 and 3 the visible walls w0, w1 (WALL: each visible wall). Basis
# functions of the window's centred coordinates (gu, gv) = ((u - uc) / 16, (v - vc) / 16):
# 1 gu, 2 gv, 3 gu^2, 4 gu gv, 5 gv^2; ALONG: a wall's coordinate along its length (its
# bottom edge), from its middle, in the same 16 px unit. A wall's image is the cube's edge
# long but only a few px wide (its projected height), so its plane is its ramp along it:
# across it a slope cannot be told from a shift of its two long edges.
TABLE, TOP, WALL = 0, 1, -1
ALONG = 6
BASIS_PX = 16.0               # the unit of every basis coordinate: Window.grad's
FACE_MODELS = {
    "flat": (),                                              # the base design only
    "plane": ((WALL, ALONG),),                               # + each wall's ramp along it
    "quad": ((TOP, 3), (TOP, 4), (TOP, 5)),                  # + a quadric on the top face
}
# Each face-model coefficient is ridged by a number of pseudo-pixels at unit basis value
# (16 px from the middle), so that a face too small to show a field keeps its base colour
# instead of trading the field for its edges' position (face_ridge):
WALL_RIDGE = 1.0              # a wall's ramp: on a sub-pixel wall (a cube near the optical
                              # axis, 0.13 px wide) the fit keeps 1 % of a drawn ramp, on walls
                              # 2.4 and 5 px wide (the widest this camera shows) 69 % and 86 %
                              # (tests/test_v3_faces.py). Set by that geometry, not by data
TOP_RIDGE = 8.0               # the top face's quadric (its band ~100 of information): chosen
                              # on the glossy dev renders and pbr train (train only) of 0.01, 1
                              # and 8, by the least summed relative median and p95 of the two
                              # (docs/v3.md, "The face model")


def face_ridge(face):
    """The ridge (pseudo-pixels) of each face-model column, faces as face_columns'."""
    return np.where(np.asarray(face) >= 2, WALL_RIDGE, TOP_RIDGE).astype(np.float64)


def wall_ids(lines):
    """The walls the design's wall columns w0[, w1] stand for (v3.geometry.Lines: two when
    the wall-wall edge splits them, else the first visible one, none when none shows)."""
    walls = list(lines.walls)
    if lines.split is not None:
        w0 = walls[1] if walls == [0, 3] else walls[0]
        return [w0, walls[0] if w0 == walls[1] else walls[1]]
    return walls[:1]


def face_columns(face_model, lines, grad, pix_t):
    """The face model's extra colour columns at the pixels pix_t (3, N) (grad: their
    Window.grad rows): (face (E,) int64, basis rows (E, N)); faces as FACE_MODELS' (WALL
    expanded to each wall column of the design). A name FACE_MODELS lacks is one UserError.
    The basis is a function of the image position only: a wall's direction is taken at
    `lines`' pose, and the step's Jacobian treats it as fixed."""
    if face_model not in FACE_MODELS:
        raise UserError(f"v3 face model {face_model!r}: not one of {', '.join(FACE_MODELS)}")
    spec = FACE_MODELS[face_model]
    if not spec:
        return np.zeros(0, np.int64), np.zeros((0, pix_t.shape[1]))
    walls = wall_ids(lines)
    face, rows = [], []
    gu, gv = grad[:, 1], grad[:, 2]
    for f, b in spec:
        for k, ff in ([(k, 2 + k) for k in range(len(walls))] if f == WALL else [(None, f)]):
            if b == ALONG:
                w = walls[k]
                a, c = lines.corners[4 + w], lines.corners[4 + (w + 1) % 4]
                t = (c - a) / max(float(np.hypot(*(c - a))), 1e-9)
                mid = 0.25 * (a + c + lines.corners[w] + lines.corners[(w + 1) % 4])
                row = ((pix_t[0] - mid[0]) * t[0] + (pix_t[1] - mid[1]) * t[1]) / BASIS_PX
            else:
                row = (grad[:, 0], gu, gv, gu * gu, gu * gv, gv * gv)[b]
            face.append(ff)
            rows.append(row)
    if not rows:                                   # a wall model, and no wall shows
        return np.zeros(0, np.int64), np.zeros((0, pix_t.shape[1]))
    return np.array(face, np.int64), np.array(rows, np.float64)
