"""A grasp sweep over several processes (hosts) with `jax.distributed`, each writing its shard.

The recipe for a sweep too large for one machine: every process runs this same script; JAX joins
them into one set of devices (`jax.distributed.initialize`), `kj.sharded` splits the batch over
all of them, each process builds only its own slice of the inputs and writes only the results
its devices hold. `merge` assembles the files. Here the grasps are the random three-soft-finger
grasps of `experiments/benchmarks/grasp_lp.py` (39 rows, 7 LP variables), seeded by index, so a
one-process run computes exactly the same batch.

Run as 2 processes of 2 CPU devices each on this machine (over the loopback address):

    python experiments/distributed/grasp_sweep.py run --out OUT --processes 2 --process-id 0 &
    python experiments/distributed/grasp_sweep.py run --out OUT --processes 2 --process-id 1
    python experiments/distributed/grasp_sweep.py merge OUT      # -> OUT/merged.npz

On a cluster, give every host the same `--coordinator host:port` (the first host's address)
and its own `--process-id`; leave `--local-devices` out to use each host's own devices (GPUs).
`tests/test_sharding.py` runs the two-process recipe and compares it with a one-process run.
"""

import argparse
import glob
import os
import sys
import time


def run(args):
    if args.local_devices:
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "")
            + f" --xla_force_host_platform_device_count={args.local_devices}"
        )
    import jax

    jax.config.update("jax_enable_x64", True)
    if args.processes > 1:
        # (CPU devices of several processes talk through gloo; GPUs use NCCL without this)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(args.coordinator, args.processes, args.process_id)
    import numpy as np
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    import kerrjax as kj

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    from grasp_lp import make_grasp

    mesh = jax.make_mesh((jax.device_count(),), ("batch",))
    if args.n % (jax.device_count()):
        raise SystemExit(f"--n must be a multiple of the {jax.device_count()} devices")
    # This process's slice of the batch: the rows its devices hold in a sharding of all n.
    per_process = args.n // jax.process_count()
    lo = jax.process_index() * per_process
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.n)[lo : lo + per_process]
    local = jax.jit(jax.vmap(make_grasp))(keys)
    sharding = NamedSharding(mesh, P("batch"))
    W, F, A, Pm = (jax.make_array_from_process_local_data(sharding, np.asarray(x)) for x in local)
    solve = kj.sharded(jax.vmap(kj.internal_forces), mesh)
    t0 = time.perf_counter()
    sol = jax.block_until_ready(solve(W, F, A, Pm))
    elapsed = time.perf_counter() - t0
    fields = {"d": sol.d, "C": sol.C, "lam": sol.lam, "result": sol.result._value}
    out = {}
    for name, x in fields.items():
        for k, shard in enumerate(x.addressable_shards):
            out[f"{name}.{k}"] = np.asarray(shard.data)
            out[f"{name}.{k}.start"] = np.int64(shard.index[0].start or 0)
    os.makedirs(args.out, exist_ok=True)
    np.savez(os.path.join(args.out, f"shard-{jax.process_index():03d}.npz"), n=args.n, **out)
    print(
        f"process {jax.process_index()}/{jax.process_count()}: {len(x.addressable_shards)} "
        f"devices of {jax.device_count()}, {per_process} grasps, {elapsed:.2f} s (with compile)"
    )


def merge(args):
    import numpy as np

    parts = sorted(glob.glob(os.path.join(args.out, "shard-*.npz")))
    if not parts:
        raise SystemExit(f"no shard-*.npz files in {args.out}")
    merged, seen = {}, {}
    for path in parts:
        with np.load(path) as z:
            n = int(z["n"])
            for key in z.files:
                if key == "n" or key.endswith(".start"):
                    continue
                name = key.rsplit(".", 1)[0]
                data, start = z[key], int(z[key + ".start"])
                if name not in merged:
                    merged[name] = np.zeros((n, *data.shape[1:]), data.dtype)
                    seen[name] = np.zeros(n, bool)
                merged[name][start : start + len(data)] = data
                seen[name][start : start + len(data)] = True
    missing = [name for name, s in seen.items() if not s.all()]
    if missing:
        raise SystemExit(f"rows missing from the shards for {missing}")
    np.savez(os.path.join(args.out, "merged.npz"), **merged)
    print(f"merged {len(parts)} files: {', '.join(f'{k} {v.shape}' for k, v in merged.items())}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="compute this process's shard of the sweep")
    r.add_argument("--out", required=True, help="folder for shard-PPP.npz")
    r.add_argument("--n", type=int, default=4096, help="grasps in the whole sweep")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--processes", type=int, default=1)
    r.add_argument("--process-id", type=int, default=0)
    r.add_argument("--coordinator", default="127.0.0.1:12355", help="host:port of process 0")
    r.add_argument(
        "--local-devices", type=int, default=2, help="CPU devices per process (0: JAX's)"
    )
    m = sub.add_parser("merge", help="assemble the shards into merged.npz")
    m.add_argument("out")
    args = ap.parse_args()
    run(args) if args.command == "run" else merge(args)


if __name__ == "__main__":
    main()
