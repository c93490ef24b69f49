"""Independent NumPy reference for the rolling-contact equations (eqs. 22, 27, 29 / eq. 30).

Written without JAX and without autodiff: hand-derived surface derivatives (sphere, ellipsoid),
the textbook geometric Jacobian of a DH chain (``J_p[:, i] = z_i × (O_t − o_i)``, ``J_o[:, i] =
z_i``) and a hand-derived angular velocity of the ``SmoothMotion`` rotation (left Jacobian of
SO(3)). Used by the tests (``scipy.integrate.solve_ivp`` cross-check) and by
``experiments/benchmarks/rolling.py`` (the peer side of the benchmark).
"""

import numpy as np


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def expm_so3(w):
    t = np.linalg.norm(w)
    k = skew(w)
    if t < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + np.sin(t) / t * k + (1 - np.cos(t)) / t**2 * k @ k


def left_jacobian(w):
    t = np.linalg.norm(w)
    k = skew(w)
    if t < 1e-6:
        return np.eye(3) + 0.5 * k + k @ k / 6.0
    return np.eye(3) + (1 - np.cos(t)) / t**2 * k + (t - np.sin(t)) / t**3 * k @ k


def dh_frames(a, alpha, d, theta):
    """Frames o_i, R_i (i = 0..n) of a standard DH chain with identity base and tool."""
    o, r = np.zeros(3), np.eye(3)
    frames = [(o, r)]
    for i in range(len(a)):
        c, s = np.cos(theta[i]), np.sin(theta[i])
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        ca, sa = np.cos(alpha[i]), np.sin(alpha[i])
        rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        o = o + r @ rz @ np.array([a[i], 0.0, d[i]])
        r = r @ rz @ rx
        frames.append((o, r))
    return frames


def dh_kinematics(a, alpha, d, theta):
    frames = dh_frames(a, alpha, d, theta)
    o_t, t_r = frames[-1]
    n = len(a)
    jp = np.zeros((3, n))
    jo = np.zeros((3, n))
    for i in range(n):
        oi, ri = frames[i]
        z = ri[:, 2]
        jp[:, i] = np.cross(z, o_t - oi)
        jo[:, i] = z
    return o_t, t_r, jp, jo


def ellipsoid(ax, u):
    """Point, tangent Jacobian, outward unit normal and its Jacobian, all by hand."""
    a, b, c = ax
    cu, su, cv, sv = np.cos(u[0]), np.sin(u[0]), np.cos(u[1]), np.sin(u[1])
    p = np.array([a * cu * cv, b * su * cv, c * sv])
    jc = np.array([[-a * su * cv, -a * cu * sv], [b * cu * cv, -b * su * sv], [0.0, c * cv]])
    m = np.array([b * c * cu * cv, a * c * su * cv, a * b * sv])
    dm = np.array(
        [
            [-b * c * su * cv, -b * c * cu * sv],
            [a * c * cu * cv, -a * c * su * sv],
            [0.0, a * b * cv],
        ]
    )
    nm = np.linalg.norm(m)
    n = m / nm
    jn = (np.eye(3) - np.outer(n, n)) @ dm / nm
    return p, jc, n, jn


def sphere(r, u):
    cu, su, cv, sv = np.cos(u[0]), np.sin(u[0]), np.cos(u[1]), np.sin(u[1])
    n = np.array([cu * cv, su * cv, sv])
    jn = np.array([[-su * cv, -cu * sv], [cu * cv, -su * sv], [0.0, cv]])
    return r * n, r * jn, n, jn


class SmoothMotionNP:
    """NumPy twin of ``kerrjax.SmoothMotion`` with hand-derived velocities."""

    def __init__(self, m):
        self.__dict__.update(
            {
                k: np.asarray(getattr(m, k))
                for k in (
                    "p0",
                    "v",
                    "lin_amp",
                    "lin_freq",
                    "lin_phase",
                    "R0",
                    "w0",
                    "spin",
                    "ang_amp",
                    "ang_freq",
                    "ang_phase",
                )
            }
        )

    def __call__(self, t):
        o = self.p0 + self.v * t + np.sin(self.lin_freq * t + self.lin_phase) @ self.lin_amp
        do = self.v + (self.lin_freq * np.cos(self.lin_freq * t + self.lin_phase)) @ self.lin_amp
        w = self.w0 + self.spin * t + np.sin(self.ang_freq * t + self.ang_phase) @ self.ang_amp
        dw = self.spin + (self.ang_freq * np.cos(self.ang_freq * t + self.ang_phase)) @ self.ang_amp
        return o, expm_so3(w) @ self.R0, do, left_jacobian(w) @ dw


def make_rhs(dh, tip_radius, obj_axes, motion):
    """θ̇′ = f(t, θ′) of eq. 30: DH finger, spherical tip, ellipsoidal object (inward normal)."""
    a, alpha, d = (np.asarray(x, float) for x in dh)
    n = len(a)

    def rhs(t, y):
        theta, ut, ub = y[:n], y[n : n + 2], y[n + 2 :]
        o_b, b_r, do_b, w_b = motion(t)
        o_t, t_r, jp, jo = dh_kinematics(a, alpha, d, theta)
        ct, jct, nt, jnt = sphere(tip_radius, ut)
        cb, jcb, nb, jnb = ellipsoid(obj_axes, ub)
        nb, jnb = -nb, -jnb  # the paper's inward object normal
        ctp, cbp = t_r @ ct, b_r @ cb
        a22 = jp - skew(ctp) @ jo
        thd = np.linalg.solve(a22, do_b - np.cross(cbp, w_b))
        s = np.block([[t_r @ jct, -b_r @ jcb], [t_r @ jnt, -b_r @ jnb]])
        rhs2 = np.concatenate([np.zeros(3), np.cross(t_r @ nt, jo @ thd) - np.cross(b_r @ nb, w_b)])
        ud = np.linalg.lstsq(s, rhs2, rcond=None)[0]
        return np.concatenate([thd, ud])

    return rhs
