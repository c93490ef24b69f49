"""The cone `K = R₊ˡ × Q^{q₁} × … × Q^{q_r}` of `solve_socp`, and its Jordan algebra.

`Q^q = {(t, u) ∈ R × R^{q-1} : ‖u‖ <= t}` is the second-order (Lorentz) cone. Everything here
acts on a stacked cone vector `v` of shape `(m, *mid, B)`: the cone axis first, a trailing batch
axis `B` (the solver's batch-last layout), and any axes in between (e.g. the columns of `G`).
Per-block scalars have shape `(B,)`, per-block vectors `(q, B)`.

The Nesterov–Todd scaling of a pair `s, z ∈ int K` is the symmetric positive definite block
matrix W with `W z = W⁻¹ s = λ` (Nesterov & Todd 1997; the formulas of Vandenberghe, "The CVXOPT
linear and quadratic cone program solvers", 2010, section 4, and of ECOS):

- on `R₊`: `W = diag(√(s/z))`, `λ = √(s z)`;
- on `Q^q`: with `J = diag(1, -I)`, `‖v‖_J = √(vᵀJv)`, `s̄ = s/‖s‖_J`, `z̄ = z/‖z‖_J`,
  `γ = √((1 + s̄ᵀz̄)/2)`, `w̄ = (s̄ + J z̄)/(2γ)` and `η = √(‖s‖_J/‖z‖_J)`:
  `W = η [[w̄₀, w̄₁ᵀ], [w̄₁, I + w̄₁w̄₁ᵀ/(1 + w̄₀)]]`.
"""

import dataclasses

import jax.numpy as jnp

__all__ = ["Cones"]


@dataclasses.dataclass(frozen=True)
class Cones:
    """The cone of `kerrjax.solve_socp`: `linear` nonnegative rows first, then one second-order
    cone per entry of `second_order`, in that order of the rows of `G x - h`.

    A second-order block of size q is `(t, u₁, …, u_{q-1})` with `‖u‖ <= t`. Static (it fixes
    the problem's structure): hashable, not a pytree.

    **Arguments:**

    - `linear`: the number of rows with `(G x - h)_i >= 0`.
    - `second_order`: the size q >= 2 of each second-order cone (3 for a friction cone
      `‖(c_x, c_y)‖ <= μ c_n`).

    **Raises:**

    `ValueError` for a negative `linear` or a cone size below 2.
    """

    linear: int = 0
    second_order: tuple[int, ...] = ()

    def __post_init__(self):
        try:
            linear = int(self.linear)
            sizes = tuple(int(q) for q in self.second_order)
        except (TypeError, ValueError):
            raise ValueError(
                "`Cones` must be given an integer `linear` and a sequence of integer cone sizes "
                f"`second_order`, got linear={self.linear!r}, second_order={self.second_order!r}"
            ) from None
        if linear < 0:
            raise ValueError(f"`linear` must be >= 0, got {linear}")
        if any(q < 2 for q in sizes):
            raise ValueError(f"`second_order` cone sizes must each be >= 2, got {sizes}")
        object.__setattr__(self, "linear", linear)
        object.__setattr__(self, "second_order", sizes)

    @property
    def size(self) -> int:
        """The number of rows m of `G` (and of s and z)."""
        return self.linear + sum(self.second_order)

    @property
    def degree(self) -> int:
        """The degree ν of the cone's barrier: one per linear row and per second-order cone."""
        return self.linear + len(self.second_order)

    def blocks(self) -> list[tuple[int, int]]:  # noqa: D102
        """`(start, size)` of each second-order cone's rows."""
        out, start = [], self.linear
        for q in self.second_order:
            out.append((start, q))
            start += q
        return out


# --- per-block helpers ---------------------------------------------------------------------
#
# Consecutive second-order cones of one size form a run, stored as one array of shape
# `(count, q, *mid, B)`: every operation below is then a few vector operations per run, not per
# cone, which keeps the solver's program (and its compile time) small for many cones.


def _runs(K: Cones) -> list[tuple[int, int, int]]:
    """`(start, count, q)` of each run of equal-size cones."""
    out: list[tuple[int, int, int]] = []
    start = K.linear
    for q in K.second_order:
        if out and out[-1][2] == q:
            s0, cnt, _ = out[-1]
            out[-1] = (s0, cnt + 1, q)
        else:
            out.append((start, 1, q))
        start += q
    return out


def _bcast(a, v):
    """Reshape a per-cone scalar `(count, B)` or vector `(count, q, B)` to broadcast against a
    run `(count, q, *mid, B)`."""
    lead = a.ndim - 1
    return a.reshape(a.shape[:lead] + (1,) * (v.ndim - lead - 1) + a.shape[-1:])


def _split(K: Cones, v):
    """The linear part and the runs `(count, q, *mid, B)` of a stacked cone vector."""
    runs = [v[s : s + c * q].reshape(c, q, *v.shape[1:]) for s, c, q in _runs(K)]
    return v[: K.linear], runs


def _join(lin, runs):
    return jnp.concatenate([lin, *(r.reshape(-1, *r.shape[2:]) for r in runs)], axis=0)


def _norm_u(v):  # ‖u‖ of each cone's (t, u) in a run (count, q, B) -> (count, B)
    return jnp.sqrt(jnp.sum(v[:, 1:] ** 2, axis=1))


def _jnorm2(v):  # vᵀ J v per cone, as (t - ‖u‖)(t + ‖u‖) against cancellation
    u = _norm_u(v)
    return (v[:, 0] - u) * (v[:, 0] + u)


def identity(K: Cones, B: int, dtype):
    """The cone's identity e (1 on linear rows, `(1, 0, …, 0)` per cone), shape `(m, B)`."""
    lin = jnp.ones((K.linear, B), dtype)
    runs = [jnp.zeros((c, q, B), dtype).at[:, 0].set(1.0) for _, c, q in _runs(K)]
    return _join(lin, runs)


def jordan_product(K: Cones, u, v):
    """`u ∘ v`: elementwise on linear rows, `(uᵀv, u₀ v₁ + v₀ u₁)` per cone; shapes `(m, B)`."""
    ul, ur = _split(K, u)
    vl, vr = _split(K, v)
    runs = []
    for a, b in zip(ur, vr):
        head = jnp.sum(a * b, axis=1)[:, None]
        runs.append(jnp.concatenate([head, a[:, :1] * b[:, 1:] + b[:, :1] * a[:, 1:]], axis=1))
    return _join(ul * vl, runs)


def jordan_divide(K: Cones, lam, v):
    """The w with `λ ∘ w = v`, for λ in the interior of K; shapes `(m, B)`."""
    ll, lr = _split(K, lam)
    vl, vr = _split(K, v)
    runs = []
    for a, b in zip(lr, vr):
        rho = _jnorm2(a)
        w0 = (a[:, 0] * b[:, 0] - jnp.sum(a[:, 1:] * b[:, 1:], axis=1)) / rho
        tail = (b[:, 1:] - w0[:, None] * a[:, 1:]) / a[:, :1]
        runs.append(jnp.concatenate([w0[:, None], tail], axis=1))
    return _join(vl / ll, runs)


def nt_scaling(K: Cones, s, z):
    """The Nesterov–Todd scaling of `s, z ∈ int K` (shapes `(m, B)`), as
    `(√(s/z) on the linear rows, [(η (count, B), w̄ (count, q, B)) per run])`."""
    sl, sr = _split(K, s)
    zl, zr = _split(K, z)
    runs = []
    for a, b in zip(sr, zr):
        sj = jnp.sqrt(jnp.maximum(_jnorm2(a), 0.0))
        zj = jnp.sqrt(jnp.maximum(_jnorm2(b), 0.0))
        sbar, zbar = a / sj[:, None], b / zj[:, None]
        gamma = jnp.sqrt((1.0 + jnp.sum(sbar * zbar, axis=1)) / 2.0)
        wbar = jnp.concatenate([sbar[:, :1] + zbar[:, :1], sbar[:, 1:] - zbar[:, 1:]], axis=1)
        runs.append((jnp.sqrt(sj / zj), wbar / (2.0 * gamma[:, None])))
    return jnp.sqrt(sl / zl), runs


def _apply(K: Cones, scaling, v, inverse: bool):
    wl, wr = scaling
    vl, vr = _split(K, v)
    out = []
    for (eta, w), b in zip(wr, vr):
        w = _bcast(w, b)
        w0, w1 = w[:, :1], w[:, 1:]
        d = jnp.sum(w1 * b[:, 1:], axis=1, keepdims=True)  # w̄₁ᵀ v₁
        if inverse:
            head = w0 * b[:, :1] - d
            tail = b[:, 1:] + (d / (1.0 + w0) - b[:, :1]) * w1
            f = 1.0 / eta
        else:
            head = w0 * b[:, :1] + d
            tail = b[:, 1:] + (d / (1.0 + w0) + b[:, :1]) * w1
            f = eta
        out.append(_bcast(f, b) * jnp.concatenate([head, tail], axis=1))
    wl = wl.reshape(wl.shape[:1] + (1,) * (vl.ndim - 2) + wl.shape[-1:])
    return _join(vl / wl if inverse else vl * wl, out)


def scale(K: Cones, scaling, v):
    """`W v` for a stacked cone vector (or matrix) `v` of shape `(m, *mid, B)`."""
    return _apply(K, scaling, v, inverse=False)


def unscale(K: Cones, scaling, v):
    """`W⁻¹ v` for a stacked cone vector (or matrix) `v` of shape `(m, *mid, B)`."""
    return _apply(K, scaling, v, inverse=True)


def max_step(K: Cones, v, dv):
    """The largest α (capped at 1) with `v + α dv ∈ K`, for `v ∈ int K`; shapes `(m, B)` ->
    `(B,)`. On a cone: the smallest positive root of `‖t + α dt‖² - ‖u + α du‖² = 0`."""
    vl, vr = _split(K, v)
    dl, dr = _split(K, dv)
    alpha = jnp.ones(v.shape[-1:], v.dtype)
    if K.linear:
        ratio = jnp.where(dl < 0, -vl / jnp.where(dl < 0, dl, -1.0), jnp.inf)
        alpha = jnp.minimum(alpha, jnp.min(ratio, axis=0))
    for a, d in zip(vr, dr):
        qa = d[:, 0] ** 2 - jnp.sum(d[:, 1:] ** 2, axis=1)
        qb = a[:, 0] * d[:, 0] - jnp.sum(a[:, 1:] * d[:, 1:], axis=1)
        qc = jnp.maximum(_jnorm2(a), 0.0)
        disc = qb * qb - qa * qc
        den = -qb + jnp.sqrt(jnp.maximum(disc, 0.0))
        hit = (disc >= 0) & (den > 0)
        root = jnp.where(hit, qc / jnp.where(hit, den, 1.0), jnp.inf)
        alpha = jnp.minimum(alpha, jnp.min(root, axis=0))
    return alpha


def in_cone_margin(K: Cones, v):
    """How far `v` is inside K: `v_i` on linear rows, then `t - ‖u‖` per cone; shape
    `(l + r, B)`."""
    vl, vr = _split(K, v)
    return jnp.concatenate([vl, *(r[:, 0] - _norm_u(r) for r in vr)], axis=0)
