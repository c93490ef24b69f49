"""The one place kerrjax touches jaxopt.

jaxopt is no longer maintained and emits a DeprecationWarning on import. We use only its implicit
differentiation decorator, import it lazily (so `import kerrjax` never imports jaxopt) and
silence that one warning so it never reaches users or fails a test run with `-W error`.
"""

import functools
import warnings


@functools.cache
def _jaxopt():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"jaxopt(\..*)?")
        warnings.filterwarnings("ignore", message=".*JAXopt is no longer maintained.*")
        import jaxopt

    return jaxopt


def custom_root(optimality_fun, **kwargs):
    """`jaxopt.implicit_diff.custom_root`, imported without its deprecation warning."""
    return _jaxopt().implicit_diff.custom_root(optimality_fun, **kwargs)
