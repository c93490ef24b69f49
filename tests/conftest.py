"""Test configuration: every test runs in float64 (the library itself never flips this).

The suite's time is mostly XLA compilation of many small programs, each run a few times on tiny
inputs: compile them with LLVM's cheaper optimisation (about 25 % less compile time, measured;
the programs and their results are the same up to rounding). A caller's own ``XLA_FLAGS`` win.
"""

import os

os.environ.setdefault(
    "XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
