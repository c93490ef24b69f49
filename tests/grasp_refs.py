"""Independent references for section-1 tests: numpy/scipy only, no kerrjax code."""

import jaxtyping
import numpy as np
from scipy.optimize import linprog

COMPONENTS = {"frictionless": 1, "point": 3, "soft": 4}

#: What a wrong shape raises: kerrjax's own `ValueError`, or, when the runtime type checker
#: (jaxtyping with beartype, on in this test suite) sees it first, its `TypeCheckError`.
SHAPE_ERRORS = (ValueError, jaxtyping.TypeCheckError)


def grasp_matrix_ref(positions, frames, models):
    """W built column by column by hand: a unit force u at p gives (u, p x u)."""
    cols = []
    for p, R, m in zip(positions, frames, models):
        tx, ty, n = R[:, 0], R[:, 1], R[:, 2]
        forces = [n] if m == "frictionless" else [tx, ty, n]
        for u in forces:
            cols.append(np.r_[u, np.cross(p, u)])
        if m == "soft":
            cols.append(np.r_[np.zeros(3), n])
    return np.array(cols).T


def random_frame(rng, normal=None):
    n = rng.normal(size=3) if normal is None else np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    a = rng.normal(size=3)
    tx = a - a @ n * n
    tx /= np.linalg.norm(tx)
    return np.stack([tx, np.cross(n, tx), n], axis=1)


def friction_rows_ref(models, mu, mu_t):
    """The paper's rows (eqs. 5, 7, 8), written out per component."""
    n = sum(COMPONENTS[m] for m in models)
    rows, start = [], 0
    for i, m in enumerate(models):
        cn = start if m == "frictionless" else start + 2
        r = np.zeros(n)
        r[cn] = 1
        rows.append(r)
        if m != "frictionless":
            for comp in (start, start + 1):
                for sgn in (1, -1):
                    r = np.zeros(n)
                    r[comp] = sgn
                    r[cn] = mu[i]
                    rows.append(r)
        if m == "soft":
            for sgn in (1, -1):
                r = np.zeros(n)
                r[start + 3] = sgn
                r[cn] = mu_t[i]
                rows.append(r)
        start += COMPONENTS[m]
    return np.array(rows)


def hand_jacobian_ref(positions, frames, models, joint_points, joint_axes):
    """τ_j = a_j · ((p - o_j) × f + m), component by component."""
    n = sum(COMPONENTS[m] for m in models)
    k, nj = joint_points.shape[:2]
    J = np.zeros((n, k * nj))
    start = 0
    for i, m in enumerate(models):
        R = frames[i]
        comps = [(R[:, 2], None)] if m == "frictionless" else [(R[:, c], None) for c in range(3)]
        if m == "soft":
            comps.append((None, R[:, 2]))
        for r, (f, mom) in enumerate(comps):
            for j in range(nj):
                a, o = joint_axes[i, j], joint_points[i, j]
                tau = a @ np.cross(positions[i] - o, f) if f is not None else a @ mom
                J[start + r, i * nj + j] = tau
        start += COMPONENTS[m]
    return J


def margin_lp_highs(W, F, A, P, distance="paper"):
    """d* (eq. 14) by scipy HiGHS, with an SVD null space. Returns (d, lam, N, C_p, status)."""
    W, F, A, P = (np.asarray(x, float) for x in (W, F, A, P))
    U, sv, Vt = np.linalg.svd(W)
    tol = 10 * max(W.shape) * np.finfo(float).eps * sv[0]
    rank = int(np.sum(sv > tol))
    N = Vt[rank:].T
    C_p = -np.linalg.pinv(W) @ F
    AN, b = A @ N, P - A @ C_p
    if distance == "euclidean":
        nrm = np.linalg.norm(AN, axis=1)
        s = np.where(nrm > 1e-12, 1 / np.where(nrm > 1e-12, nrm, 1), 1)
        AN, b = AN * s[:, None], b * s
    G = np.hstack([AN, -np.ones((len(b), 1))])
    c = np.zeros(G.shape[1])
    c[-1] = -1
    r = linprog(c, A_ub=-G, b_ub=-b, bounds=[(None, None)] * G.shape[1], method="highs")
    if r.status == 3:
        return np.inf, None, N, C_p, "unbounded"
    assert r.status == 0, r.message
    return -r.fun, r.x[:-1], N, C_p, "optimal"
