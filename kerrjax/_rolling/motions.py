"""Prescribed object motions `motion(t) -> (O_b, B_r)` for `roll`."""

import equinox as eqx
import jax.numpy as jnp

from .._core.rotations import so3_exp
from .._core.types import Array, ArrayLike, Float

__all__ = ["SmoothMotion"]


def _or_zeros(x: Float[ArrayLike, "..."] | None, shape: tuple[int, ...]) -> Array:
    return jnp.zeros(shape) if x is None else jnp.asarray(x, float)


class SmoothMotion(eqx.Module):
    """A smooth object motion `motion(t) -> (O_b, B_r)`: drift plus sums of sines.

    `O_b(t) = p0 + v t + Σ_k A_k sin(f_k t + φ_k)` and `B_r(t) = exp(w(t)⊗) R0` with
    `w(t) = w0 + s t + Σ_k B_k sin(g_k t + ψ_k)` (`s` a constant spin vector). Build one
    through a given start pose with `SmoothMotion.through`; `SmoothMotion.reversed` gives the
    motion `t ↦ motion(T − t)` exactly (same class, so no recompilation).

    **Fields:**

    - `p0`, `v`: shape `(3,)`; length, length/s.
    - `lin_amp` `(K, 3)` length, `lin_freq` `(K,)` rad/s, `lin_phase` `(K,)` rad.
    - `R0`: shape `(3, 3)`.
    - `w0`, `spin`: shape `(3,)`; rad, rad/s.
    - `ang_amp` `(K, 3)` rad, `ang_freq` `(K,)` rad/s, `ang_phase` `(K,)` rad.
    """

    p0: Float[Array, "3"]
    v: Float[Array, "3"]
    lin_amp: Float[Array, "K 3"]
    lin_freq: Float[Array, " K"]
    lin_phase: Float[Array, " K"]
    R0: Float[Array, "3 3"]
    w0: Float[Array, "3"]
    spin: Float[Array, "3"]
    ang_amp: Float[Array, "K 3"]
    ang_freq: Float[Array, " K"]
    ang_phase: Float[Array, " K"]

    def __call__(self, t: Float[ArrayLike, ""]) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
        """The pose `(O_b, B_r)` at time `t` (seconds)."""
        lin = jnp.sin(self.lin_freq * t + self.lin_phase)
        ang = jnp.sin(self.ang_freq * t + self.ang_phase)
        w = self.w0 + self.spin * t + ang @ self.ang_amp
        return self.p0 + self.v * t + lin @ self.lin_amp, so3_exp(w) @ self.R0

    @classmethod
    def through(
        cls,
        pose: tuple,
        *,
        v: Float[ArrayLike, "3"] | None = None,
        lin_amp: Float[ArrayLike, "K 3"] | None = None,
        lin_freq: Float[ArrayLike, " K"] | None = None,
        lin_phase: Float[ArrayLike, " K"] | None = None,
        spin: Float[ArrayLike, "3"] | None = None,
        ang_amp: Float[ArrayLike, "K 3"] | None = None,
        ang_freq: Float[ArrayLike, " K"] | None = None,
        ang_phase: Float[ArrayLike, " K"] | None = None,
    ) -> "SmoothMotion":
        """The motion with the given terms whose pose at `t = 0` is `pose = (O_b, B_r)`.

        **Arguments:**

        - `pose`: the start pose `(O_b (3,), B_r (3, 3))`, e.g. from `place_object`.
        - the other arguments: the fields of the same names (zero if not given; `K = 1`
          without `lin_amp`).

        **Returns:**

        A `SmoothMotion` with `motion(0) == pose`.
        """
        o, r = (jnp.asarray(x, float) for x in pose)
        lin_amp = _or_zeros(lin_amp, (1, 3))
        k = lin_amp.shape[0]
        lin_phase = _or_zeros(lin_phase, (k,))
        ang_amp = _or_zeros(ang_amp, (k, 3))
        ang_phase = _or_zeros(ang_phase, (k,))
        return cls(
            p0=o - jnp.sin(lin_phase) @ lin_amp,
            v=_or_zeros(v, (3,)),
            lin_amp=lin_amp,
            lin_freq=_or_zeros(lin_freq, (k,)),
            lin_phase=lin_phase,
            R0=so3_exp(jnp.sin(ang_phase) @ ang_amp).T @ r,
            w0=jnp.zeros(3),
            spin=_or_zeros(spin, (3,)),
            ang_amp=ang_amp,
            ang_freq=_or_zeros(ang_freq, (k,)),
            ang_phase=ang_phase,
        )

    def reversed(self, T: Float[ArrayLike, ""]) -> "SmoothMotion":
        """The motion `t ↦ self(T − t)`: drives `−V_b(T − t)` (same class and shapes)."""
        return SmoothMotion(
            p0=self.p0 + self.v * T,
            v=-self.v,
            lin_amp=self.lin_amp,
            lin_freq=-self.lin_freq,
            lin_phase=self.lin_freq * T + self.lin_phase,
            R0=self.R0,
            w0=self.w0 + self.spin * T,
            spin=-self.spin,
            ang_amp=self.ang_amp,
            ang_freq=-self.ang_freq,
            ang_phase=self.ang_freq * T + self.ang_phase,
        )
