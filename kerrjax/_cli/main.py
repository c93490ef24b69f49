"""The `kerrjax` command.

`kerrjax paper` (the default) reruns the paper: the Fig. 2/3 internal-force example, the
rolling-contact demo and the workspace figures. `kerrjax grasp FILE` solves a user's grasp;
`kerrjax design FILE` designs one (contacts on an object surface for a set of task wrenches).
`kerrjax roll` and `kerrjax workspace` run one section each. Figures go to `--out`.

Every failure is one line on stderr and a non-zero exit status, never a traceback: a usage
error, an unusable `--out` or a malformed file (2) each name what is wrong, before anything is
computed; an unexpected exception is reported as an internal error (1), with its traceback only
where the environment variable `KERRJAX_DEBUG` is set (to anything but "" or "0").
"""

import argparse
import contextlib
import importlib
import os
import pathlib
import sys
import tempfile
import types
from typing import Any

import numpy as np

from .._core.progress import ProgressLike
from .._core.results import code_of, result_from_code
from .._core.stored import stored_call

_DESCRIPTION = (__doc__ or "").split("\n\n")[1]  # the paragraph on the commands


class CommandError(Exception):
    """An expected failure of a command: its message is printed, as one line, with exit status
    2 (a usage error, an unusable `--out`); `prog`, where given, names the command."""

    def __init__(self, message: str, prog: str | None = None):
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own: usage and message on two lines, then exit
        raise CommandError(f"{message} (see `{self.prog} --help`)", self.prog)


def printable(text: str) -> str:
    """A path or message on one line: non-printable characters escaped."""
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


def prepare_out(out: str) -> pathlib.Path:
    """The `--out` folder, created if missing and checked writable (a file is created there and
    removed), or a `CommandError` saying why not: an existing file, a folder that cannot be
    created (under a file, in /proc, ...) or one that cannot be written."""
    path = pathlib.Path(out)
    shown = repr(printable(out))
    try:
        if path.exists() and not path.is_dir():
            raise CommandError(f"`--out` must be a folder, got {shown}, an existing file")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            where = f"{printable(str(e.filename))}: " if e.filename not in (None, out) else ""
            raise CommandError(
                f"`--out` must be a folder that can be created, got {shown} ({where}{e.strerror})"
            ) from None
        try:
            with tempfile.TemporaryFile(dir=path, prefix=".kerrjax-"):
                pass
        except OSError as e:
            raise CommandError(
                f"`--out` must be a folder that can be written, got {shown} ({e.strerror})"
            ) from None
    except ValueError as e:  # a NUL byte in the path
        raise CommandError(f"`--out` must be a valid path, got {shown} ({e})") from None
    return path


def _enable_x64():
    import jax

    # The command line is an application, not a library: it may choose float64 for itself.
    jax.config.update("jax_enable_x64", True)


def _fmt(a) -> str:
    return np.array2string(np.asarray(a), precision=4, suppress_small=True, max_line_width=100)


def _fig2_forces(W, F, A, P, N) -> dict:
    """`internal_forces` of the Fig. 2 example, as a dict of arrays (a stored program)."""
    import kerrjax as kj

    sol = kj.internal_forces(W, F, A, P, N=N)
    names = ("lam", "d", "C", "C_p", "margins")
    return {**{k: getattr(sol, k) for k in names}, "result": code_of(sol.result)}


def _grasp_job(outdir: pathlib.Path) -> int:
    import kerrjax as kj

    ex = kj.paper_example()
    sol = stored_call("fig2_forces", _fig2_forces, ex.W, ex.F, ex.A, ex.P, ex.N)
    sol["result"] = result_from_code(sol["result"], kj.GraspResults)
    sol = types.SimpleNamespace(**sol)
    print("== Section 1: internal grasp forces, the paper's Fig. 2 example ==")
    print(f"mu = {ex.mu}, mu_t = {ex.mu_t}, tau_max = -tau_min = {ex.tau_max}")
    print("W =\n" + _fmt(ex.W))
    print("F =", _fmt(ex.F))
    print("N (the paper's basis) =\n" + _fmt(ex.N))
    print("C_p =", _fmt(sol.C_p))
    print("hand Jacobian (reconstructed, see README) J =\n" + _fmt(ex.J))
    print("lambda* =", _fmt(sol.lam))
    print(f"d* = {float(sol.d):.6f}")
    print("C* = C_p + N lambda* =", _fmt(sol.C))
    print("result:", kj.GraspResults[sol.result] or "successful")
    binding = [ex.labels[i] for i in np.flatnonzero(np.asarray(sol.margins) < float(sol.d) + 1e-7)]
    print("binding constraints:", ", ".join(binding))
    AN, b = np.asarray(ex.A @ ex.N), np.asarray(ex.P - ex.A @ sol.C_p)
    try:
        import matplotlib
    except ImportError:  # pragma: no cover
        print("(matplotlib missing: no figure; pip install 'kerrjax[plot]')")
        return 0
    from ..plot import constraint_polygon_figure

    matplotlib.use("Agg")  # the command writes files: its own choice (kerrjax.plot never switches)
    path = outdir / "fig3_constraint_polygon.png"
    constraint_polygon_figure(
        AN,
        b,
        sol.lam,
        labels=ex.labels,
        path=path,
        xlim=(0, 9),
        ylim=(-4, 4),
        title="Fig. 3: constraint polygon in the λ1–λ2 plane",
    )
    print(f"wrote {path}")
    return 0


def _user_grasp(path: str) -> int:
    from .._grasp.grasp_file import GraspFileError, load_grasp

    try:
        g = load_grasp(path)
    except GraspFileError as e:
        print(f"kerrjax grasp: {printable(path)}: {e}", file=sys.stderr)
        return 2
    _enable_x64()
    import kerrjax as kj

    k = len(g["model"])
    W = kj.grasp_matrix(g["positions"], g["frames"], g["model"])
    rows = [kj.friction_constraints(g["model"], g["mu"], g["mu_t"], facets=g["facets"])]
    if "J" in g:
        rows.append(kj.torque_constraints(g["J"], g["tau_min"], g["tau_max"]))
    if "normal_max" in g:
        rows.append(kj.normal_force_limits(g["model"], g["normal_max"]))
    A, P = kj.stack_constraints(*rows)
    sol = kj.internal_forces(W, g["F"], A, P, distance=g["distance"])
    print(
        f"{k} contacts ({', '.join(g['model'])}), {A.shape[0]} constraint rows, "
        f"null space of dimension {sol.N.shape[1]}"
    )
    print("lambda* =", _fmt(sol.lam))
    print(f"d* = {float(sol.d):.6g}")
    print("C* =", _fmt(sol.C))
    msg = kj.GraspResults[sol.result]
    print("result:", msg or "successful")
    # exit 0 where a grasp satisfying every constraint exists (d* >= 0, also unbounded)
    return 0 if bool(sol.feasible) else 1


def _section(
    module: str, outdir: pathlib.Path, save: bool = False, progress: ProgressLike = "auto"
) -> int:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        print(f"(not available in this build: {e})")
        return 1
    mod.demo(outdir, save=save, progress=progress)
    return 0


def _parse(argv=None) -> argparse.Namespace:
    parser = _Parser(prog="kerrjax", description=_DESCRIPTION)
    parser.add_argument("--out", default="kerrjax-out", help="folder for figures (created)")
    no_cache = "do not use the persistent compilation cache (also: KERRJAX_CACHE=0)"
    parser.add_argument("--no-cache", action="store_true", help=no_cache)
    # `--out` is accepted after the subcommand too; there its default is suppressed so that
    # it cannot override a `--out` given before the subcommand.
    common = _Parser(add_help=False)
    common.add_argument("--out", default=argparse.SUPPRESS, help="folder for figures (created)")
    common.add_argument("--no-cache", action="store_true", default=argparse.SUPPRESS, help=no_cache)
    save = "also write the results as data files into --out (kerrjax.io: CSV, NPZ, PLY)"
    parser.add_argument("--save", action="store_true", help=save)
    common.add_argument("--save", action="store_true", default=argparse.SUPPRESS, help=save)
    progress = (
        "progress bars of the long steps (design starts, the spatial workspace grid): auto "
        "(default: when stderr is a terminal), on or off"
    )
    choices = ("auto", "on", "off")
    parser.add_argument("--progress", choices=choices, default="auto", help=progress)
    common.add_argument("--progress", choices=choices, default=argparse.SUPPRESS, help=progress)
    sub = parser.add_subparsers(dest="cmd")
    sub.add_parser("paper", parents=[common], help="rerun the paper's three analyses (default)")
    g = sub.add_parser(
        "grasp", parents=[common], help="optimal internal forces of a grasp file (JSON or TOML)"
    )
    g.add_argument("file")
    d = sub.add_parser(
        "design",
        parents=[common],
        help="optimize contacts on an object surface for task wrenches (JSON or TOML file)",
    )
    d.add_argument("file")
    sub.add_parser("roll", parents=[common], help="rolling-contact demo (section 2)")
    sub.add_parser("workspace", parents=[common], help="workspace figures (section 3)")
    return parser.parse_args(argv)


def _debug() -> bool:
    return os.environ.get("KERRJAX_DEBUG", "") not in ("", "0")


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(printable(line) for line in str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main(argv=None) -> int:
    """Run the `kerrjax` command with `argv` (default `sys.argv[1:]`); return its exit status.

    Failures are one line on stderr: 2 for a usage error, an unusable `--out` or a malformed
    file, 1 for an unexpected exception ("internal error"; `KERRJAX_DEBUG=1` re-raises it), 130
    for an interrupt.
    """
    prog = "kerrjax"
    try:
        args = _parse(argv)
        prog = f"kerrjax {args.cmd or 'paper'}"
        status = _run(args)
        sys.stdout.flush()  # here, so that a closed pipe is caught below, not at exit
        return status
    except CommandError as e:
        print(f"{e.prog or prog}: {printable(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if _debug():
            raise
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `kerrjax paper | head`: stop quietly, as other commands do
        try:  # nothing more reaches the closed pipe, not even the flush at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # pragma: no cover - stdout without a file descriptor
            pass
        return 1
    except Exception as e:
        if _debug():
            raise
        if isinstance(e, OSError) and e.strerror:  # the system's: a figure not written, ...
            where = "" if e.filename is None else f"{printable(str(e.filename))}: "
            print(f"{prog}: {_one_line(where + e.strerror)}", file=sys.stderr)
        elif isinstance(e, MemoryError):
            print(f"{prog}: out of memory ({_one_line(str(e)) or 'MemoryError'})", file=sys.stderr)
        else:
            print(
                f"{prog}: internal error: {type(e).__name__}: {_one_line(str(e))} "
                "(rerun with KERRJAX_DEBUG=1 for the traceback)",
                file=sys.stderr,
            )
        return 1


@contextlib.contextmanager
def _cacheable_checks():
    """Equinox's run-time checks (`eqx.error_if`, which diffrax uses on its own arguments:
    the sign of dt0, the order of the save times) as NaN instead of a host callback, for the
    command's run; restored after it.

    JAX's persistent cache never stores a program with a host callback, so with the checks as
    callbacks every `kerrjax roll` compiled its solve again (about 25 s). Equinox offers the
    choice only as `EQX_ON_ERROR`, read when equinox is imported (before this module runs), so
    the command sets equinox's module value for itself, as it chooses float64 for itself; the
    command passes only its own, valid arguments to those checks. Nothing is changed where the
    value is not found (another equinox) or is set already (`EQX_ON_ERROR` in the
    environment)."""
    try:
        errors: Any = importlib.import_module("equinox._errors")
    except ImportError:  # pragma: no cover
        yield
        return
    before = getattr(errors, "EQX_ON_ERROR", None)
    if before != "raise" or "EQX_ON_ERROR" in os.environ:
        yield
        return
    errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        errors.EQX_ON_ERROR = before


def _run(args: argparse.Namespace) -> int:
    # kerrjax's progress= option
    progress: ProgressLike = {"on": True, "off": False}.get(args.progress, "auto")
    if args.no_cache:
        return _command(args, progress)
    from .._core.cache import enable_compilation_cache

    where = enable_compilation_cache(min_compile_time=0.0)  # compile once per machine
    if where is None:
        return _command(args, progress)
    from .._core.stored import stored_programs

    # and trace once per machine: the largest programs are stored as exported programs
    with _cacheable_checks(), stored_programs(where / "programs"):
        return _command(args, progress)


def _command(args: argparse.Namespace, progress: ProgressLike) -> int:
    cmd = args.cmd or "paper"
    if cmd == "grasp":  # no figures: `--out` is not used
        return _user_grasp(args.file)
    if cmd == "design":  # the file first, then `--out` (see run_design)
        from .design_cmd import run_design

        _enable_x64()
        return run_design(args.file, args.out, progress=progress)
    outdir = prepare_out(args.out)  # before anything is computed
    _enable_x64()
    if cmd == "roll":
        return _section("kerrjax._cli.rolling_demo", outdir, args.save, progress)
    if cmd == "workspace":
        return _section("kerrjax._cli.workspace_demo", outdir, args.save, progress)
    status = _grasp_job(outdir)
    for module in ("kerrjax._cli.rolling_demo", "kerrjax._cli.workspace_demo"):
        print()
        status |= _section(module, outdir, args.save, progress)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
