"""The `kerrjax` command.

`kerrjax paper` (the default) reruns the paper: the Fig. 2/3 internal-force example, the
rolling-contact demo and the workspace figures. `kerrjax grasp FILE` solves a user's grasp;
`kerrjax design FILE` designs one (contacts on an object surface for a set of task wrenches).
`kerrjax roll` and `kerrjax workspace` run one section each. Figures go to `--out`.
"""

import argparse
import importlib
import pathlib
import sys

import numpy as np

_DESCRIPTION = (__doc__ or "").split("\n\n")[1]  # the paragraph on the commands


def _enable_x64():
    import jax

    # The command line is an application, not a library: it may choose float64 for itself.
    jax.config.update("jax_enable_x64", True)


def _fmt(a) -> str:
    return np.array2string(np.asarray(a), precision=4, suppress_small=True, max_line_width=100)


def _grasp_job(outdir: pathlib.Path) -> int:
    import kerrjax as kj

    ex = kj.paper_example()
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=ex.N)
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
        from ..plot import constraint_polygon_figure
    except ImportError:  # pragma: no cover
        print("(matplotlib missing: no figure; pip install 'kerrjax[plot]')")
        return 0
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
        print(f"kerrjax grasp: {path}: {e}", file=sys.stderr)
        return 2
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


def _section(module: str, outdir: pathlib.Path) -> int:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        print(f"(not available in this build: {e})")
        return 1
    mod.demo(outdir)
    return 0


def _parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="kerrjax", description=_DESCRIPTION)
    parser.add_argument("--out", default="kerrjax-out", help="folder for figures (created)")
    # `--out` is accepted after the subcommand too; there its default is suppressed so that
    # it cannot override a `--out` given before the subcommand.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", default=argparse.SUPPRESS, help="folder for figures (created)")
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


def main(argv=None) -> int:
    args = _parse(argv)
    _enable_x64()
    outdir = pathlib.Path(args.out)
    cmd = args.cmd or "paper"
    if cmd == "grasp":
        return _user_grasp(args.file)
    if cmd == "design":
        from .design_cmd import run_design

        return run_design(args.file, outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    if cmd == "roll":
        return _section("kerrjax._cli.rolling_demo", outdir)
    if cmd == "workspace":
        return _section("kerrjax._cli.workspace_demo", outdir)
    status = _grasp_job(outdir)
    for module in ("kerrjax._cli.rolling_demo", "kerrjax._cli.workspace_demo"):
        print()
        status |= _section(module, outdir)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
