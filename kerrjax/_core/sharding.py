"""Batches spread over devices: JAX's own sharding (a `Mesh`, `shard_map`), never a gather.

Two pieces, one job each:

- `map_shards` (and `per_shard`, its form for the body of a `custom_vmap` batching rule) runs
  a batched computation per shard. When the batch it receives is sharded along explicit mesh
  axes (`jax.sharding.AxisType.Explicit`, the default of `jax.make_mesh`), it runs once per
  shard inside `jax.shard_map`, on that shard's elements, and its outputs stay sharded the
  same way. Without it, the rules' chunk loops (`lax.map`, `fori_loop`, `roll_batch`'s
  narrowing lanes) would either fail to trace under explicit sharding or make XLA gather the
  whole batch onto every device.
- `sharded(fn, mesh)` is the user's way to run any batched function over a mesh: inputs are
  split along their leading axis, `fn` runs per device on its shard, outputs come back sharded.
  It works with either kind of mesh axis, and with functions of the user's own.

A batch axis is sharded over a whole 1-D mesh, or over the mesh axes that the leading entry of
its `PartitionSpec` names; its size must be a multiple of the number of shards (as JAX itself
requires of an evenly sharded array).
"""

import contextlib
import functools
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

from .compile import fast_jit

__all__ = [
    "batch_mesh",
    "explain_vmap_sharding",
    "local_mesh",
    "map_shards",
    "per_shard",
    "shardable",
    "sharded",
]


def _explicit_batch_axes(x):
    """`(mesh, axes)` if `x`'s type says its leading axis is sharded over explicit mesh axes."""
    sharding = getattr(jax.typeof(x), "sharding", None)
    spec = getattr(sharding, "spec", ())
    if not spec or spec[0] is None:
        return None
    mesh = sharding.mesh  # pyright: ignore[reportOptionalMemberAccess]
    axes = spec[0] if isinstance(spec[0], tuple) else (spec[0],)
    if not all(mesh._name_to_type[a] == AxisType.Explicit for a in axes):
        return None
    return mesh, axes


def _num_shards(mesh, axes) -> int:
    return math.prod(mesh.shape[a] for a in axes)


def map_shards(fn: Callable, size: int, batched, *args):
    """`fn(size, *args)`, run once per shard where the batch is explicitly sharded.

    **Arguments:**

    - `fn`: `(size, *args) -> out`, a batch of `size` elements to a batch (every array leaf of
      `out` has the batch axis first).
    - `size`: the batch size.
    - `batched`: one bool per leaf of `args` (`jax.tree.leaves(args)`): whether that leaf
      carries the batch axis first. Non-array leaves must be `False`; they are static.
    - `args`: the arguments.

    **Returns:**

    `fn(size, *args)` if no batched leaf is sharded along its leading axis over explicit mesh
    axes. Otherwise the batched leaves are split over those axes (each device runs `fn` on
    `size / shards` elements), the shared array leaves are copied to every device, and the
    output is sharded along its leading axis the same way. Non-array outputs pass through.
    """
    leaves, tree = jax.tree.flatten(args)
    flags = list(batched)
    if len(flags) != len(leaves):
        raise ValueError(f"`batched` must have one flag per leaf ({len(leaves)}), got {len(flags)}")
    found = next(
        (f for f in (_explicit_batch_axes(x) for x, b in zip(leaves, flags) if b) if f), None
    )
    if found is None:
        return fn(size, *args)
    mesh, axes = found
    local = size // _num_shards(mesh, axes)
    lead = PartitionSpec(axes)
    arrays = [isinstance(x, jax.Array) for x in leaves]
    specs = tuple(lead if b else PartitionSpec() for b, a in zip(flags, arrays) if a)
    # Every batched leaf takes the same split (and every shared leaf is whole on each device)
    # before entering the map; leaves already laid out so pass unchanged.
    dyn = [
        jax.sharding.reshard(x, NamedSharding(mesh, s))
        for x, s in zip((x for x, a in zip(leaves, arrays) if a), specs)
    ]

    static_out = []

    def body(*local_dyn):
        it = iter(local_dyn)
        local_leaves = [next(it) if a else x for x, a in zip(leaves, arrays)]
        out = fn(local, *jax.tree.unflatten(tree, local_leaves))
        # (non-array outputs, such as a Python step budget, pass around the map)
        out, static = eqx.partition(out, eqx.is_array)
        static_out.append(static)
        for x in jax.tree.leaves(out):
            if jnp.ndim(x) == 0:
                raise ValueError("a sharded batch's outputs must all carry the batch axis first")
        return out

    # (check_vma off: the bodies use no collectives, and the library's loops mix constants and
    # per-device values in their branches and carries, which the check would reject)
    out = jax.shard_map(body, mesh=mesh, in_specs=specs, out_specs=lead, check_vma=False)(*dyn)
    return eqx.combine(out, static_out[0])


def per_shard(rule: Callable, axis_size: int, in_batched, *args):
    """A `custom_vmap` rule's `rule(axis_size, in_batched, *args)`, run once per shard of an
    explicitly sharded batch (`map_shards`); `rule`'s outputs must all be batched."""
    flags = jax.tree.leaves(in_batched)
    out_flags = []

    def fn(size, *args):
        out, out_batched = rule(size, in_batched, *args)
        out_flags.append(out_batched)
        return out

    out = map_shards(fn, axis_size, flags, *args)
    return out, out_flags[0]


def shardable(fn: Callable) -> Callable:
    """`fn`, whose `jax.vmap` runs once per shard where the batch is sharded on explicit mesh
    axes (`per_shard`); for functions with no batching rule of their own whose vmapped form JAX
    cannot partition (an index into a shared table by per-element indices, for one).

    **Arguments:**

    - `fn`: a function of arrays (pytrees of arrays) to arrays.

    **Returns:**

    A function equal to `fn` and differentiable as `fn` is (its `jax.jvp` is `fn`'s, so
    `jax.grad` and `jax.vmap(jax.grad(...))` take `fn`'s own path, unsharded).
    """

    def rule(axis_size, in_batched, *args):
        axes = tuple(jax.tree.map(lambda b: 0 if b else None, in_batched))
        out = jax.vmap(fn, in_axes=axes)(*args)
        return out, jax.tree.map(lambda _: True, out)

    batched = jax.custom_batching.custom_vmap(fn)
    batched.def_vmap(functools.partial(per_shard, rule))
    wrapped = jax.custom_jvp(batched)
    wrapped.defjvp(lambda primals, tangents: jax.jvp(fn, primals, tangents))
    return wrapped


@contextlib.contextmanager
def explain_vmap_sharding(name: str, instead: str):
    """Turn JAX's error for a `jax.vmap` over a batch sharded on explicit mesh axes, in code that
    cannot trace it (diffrax's solves, with JAX 0.10 and diffrax 0.7), into a `ValueError` that
    says what to call instead."""
    try:
        yield
    except Exception as e:  # (ValueError, or JAX's private ShardingTypeError)
        if "is not found in mesh" not in str(e) and type(e).__name__ != "ShardingTypeError":
            raise
        raise ValueError(
            f"`jax.vmap({name})` over a batch sharded on explicit mesh axes cannot be traced "
            f"(diffrax's solve sees the batch's mesh without a context mesh); use {instead}"
        ) from e


def batch_mesh(mesh: Mesh | None = None) -> Mesh:
    """The mesh to spread a batch over: `mesh`, else the context mesh (`jax.set_mesh`), else a
    1-D mesh `("batch",)` of every device (explicit axes)."""
    if mesh is not None:
        if not isinstance(mesh, Mesh):
            raise TypeError(f"`mesh` must be a jax.sharding.Mesh or None, got {mesh!r}")
        return mesh
    context = jax.sharding.get_mesh()
    if isinstance(context, Mesh) and not context.empty:
        return context
    return jax.make_mesh((jax.device_count(),), ("batch",), axis_types=(AxisType.Explicit,))


def local_mesh(mesh: Mesh | None = None) -> Mesh:
    """`mesh`, else a 1-D mesh `("batch",)` of this process's devices (auto axes): the mesh of
    host-driven loops (the workspace grids), whose results come back to this process."""
    if mesh is not None:
        if not isinstance(mesh, Mesh):
            raise TypeError(f"`mesh` must be a jax.sharding.Mesh or None, got {mesh!r}")
        return mesh
    devices = jax.local_devices()
    return jax.make_mesh((len(devices),), ("batch",), axis_types=(AxisType.Auto,), devices=devices)


def sharded(
    fn: Callable,
    mesh: Mesh | None = None,
    *,
    in_axes: int | None | tuple = 0,
    axis: str | tuple[str, ...] | None = None,
) -> Callable:
    """Run a batched function with its batch split over the devices of a mesh.

    `sharded(fn)(*args)` computes `fn(*args)`, where `fn` maps a batch to a batch (leading axis
    B on every batched input and on every output, as `jax.vmap(kj.internal_forces)` or
    `kj.roll_batch` do): each device runs `fn` on its B / D elements, so kerrjax's batching
    rules (chunk loops, `roll_batch`'s lanes) run per device, and the outputs stay split over
    the devices (`NamedSharding(mesh, P(axis))`), never gathered onto one. The answers are those
    of `fn(*args)` on one device.

    **Arguments:**

    - `fn`: a batched function of arrays and pytrees; its array outputs must all carry the batch
      axis first.
    - `mesh`: a `jax.sharding.Mesh`; default the context mesh (`jax.set_mesh`), else a 1-D mesh
      over every device (several CPU devices: `XLA_FLAGS=--xla_force_host_platform_device_count=D`
      before JAX starts; several hosts: `jax.distributed.initialize` first).
    - `in_axes`: as in `jax.vmap`, a prefix of the arguments: `0` where the leading axis is the
      batch, `None` where an argument is shared by every element (it is copied to each device).
    - `axis`: the mesh axis (or axes) the batch is split over; default every axis of `mesh`.

    **Returns:**

    A function with `fn`'s signature, compiled with `equinox.filter_jit` (non-array leaves are
    static, as in `fn`'s own call) and kerrjax's compiler options (`fast_compile_options`: on
    CPU the older fusion code generator, which compiles large programs about twice as fast).

    **Raises:**

    `ValueError` (at trace time) if a batched argument's leading axis differs between arguments
    or is not a multiple of the number of shards (pad the batch, e.g. by repeating its last
    element, and drop the padding from the outputs). `TypeError` for a `mesh` that is not a Mesh.
    """
    mesh = batch_mesh(mesh)
    axes = (
        tuple(mesh.axis_names) if axis is None else (axis if isinstance(axis, tuple) else (axis,))
    )
    for a in axes:
        if a not in mesh.axis_names:
            raise ValueError(f"`axis` must name axes of the mesh {mesh.axis_names}, got {axis!r}")
    shards = _num_shards(mesh, axes)
    lead = PartitionSpec(axes)

    @functools.partial(fast_jit, filter=True)
    def run(*args):
        axes_tree = in_axes if isinstance(in_axes, tuple) else (in_axes,) * len(args)
        if len(axes_tree) != len(args):
            raise ValueError(
                f"`in_axes` must have one entry per argument ({len(args)}), got {in_axes!r}"
            )
        dyn, static = eqx.partition(args, eqx.is_array)
        flags = jax.tree.leaves(
            jax.tree.map(
                lambda ax, sub: jax.tree.map(lambda _: ax is not None, sub),
                axes_tree,
                dyn,
                is_leaf=lambda x: x is None,
            ),
            is_leaf=lambda x: isinstance(x, bool),
        )
        leaves, tree = jax.tree.flatten(dyn)
        sizes = {x.shape[0] if x.ndim else None for x, b in zip(leaves, flags) if b}
        if len(sizes) != 1 or None in sizes:
            raise ValueError(
                f"batched arguments must share one leading (batch) axis, got sizes {sizes}"
            )
        size = sizes.pop()
        if size is None or size % shards:
            raise ValueError(
                f"the batch size must be a multiple of the {shards} shards of the mesh, got "
                f"{size}; pad the batch (e.g. repeat its last element) and drop the padding"
            )
        specs = tuple(lead if b else PartitionSpec() for b in flags)
        # (on explicit mesh axes shard_map takes its inputs laid out as its specs say)
        if any(mesh._name_to_type[a] == AxisType.Explicit for a in mesh.axis_names):
            leaves = [
                jax.sharding.reshard(x, NamedSharding(mesh, s)) for x, s in zip(leaves, specs)
            ]

        def body(*local):
            return fn(*eqx.combine(jax.tree.unflatten(tree, local), static))

        return jax.shard_map(body, mesh=mesh, in_specs=specs, out_specs=lead, check_vma=False)(
            *leaves
        )

    return run
