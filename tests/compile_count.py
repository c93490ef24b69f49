"""A test helper: the XLA compilations that a block of code triggers."""

import contextlib
import logging

import jax


@contextlib.contextmanager
def compilations():
    """Collect the "Finished XLA compilation" messages of the block into the yielded list
    (JAX's `log_compiles`, read from the `jax` logger)."""
    seen: list[str] = []

    class Count(logging.Handler):
        def emit(self, record):
            if "Finished XLA compilation" in record.getMessage():
                seen.append(record.getMessage())

    handler, logger = Count(), logging.getLogger("jax")
    logger.addHandler(handler)
    try:
        with jax.log_compiles(True):
            yield seen
    finally:
        logger.removeHandler(handler)
