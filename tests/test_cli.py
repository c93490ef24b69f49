"""The command line (section 1 parts) and the README's section-1 example."""

import json
import pathlib
import re

import numpy as np
import pytest
from grasp_refs import margin_lp_highs

import kerrjax as kj
from kerrjax._cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]

PAPER_GRASP = {
    "contacts": [
        {"position": [0, -1, 0], "frame": [[0, 0, 1], [1, 0, 0], [0, 1, 0]], "model": "soft"},
        {"position": [0, 1, 0], "frame": [[1, 0, 0], [0, 0, 1], [0, -1, 0]], "model": "soft"},
    ],
    "mu": 0.25,
    "mu_t": 0.5,
    "F": [0, 1, 1, 0, 0, 0],
    "J": [
        [1, 0.5, 0, 0],
        [0, 0, 0, 0],
        [-1, -0.5, 0, 0],
        [0, 0, 0, 0],
        [0, 0, 0, 0],
        [0, 0, -1, -0.5],
        [0, 0, 1, 0.5],
        [0, 0, 0, 0],
    ],
    "tau_min": -5,
    "tau_max": 5,
}


def test_paper_grasp_job_prints_results_and_writes_figure(tmp_path, capsys):
    from kerrjax._cli.main import _grasp_job

    assert _grasp_job(tmp_path) == 0
    out = capsys.readouterr().out
    assert "d* = 0.300000" in out
    lam = re.search(r"lambda\* = \[\s*(\S+)", out).group(1)
    np.testing.assert_allclose(float(lam), 3.7 * np.sqrt(2.0), rtol=1e-4)
    assert (tmp_path / "fig3_constraint_polygon.png").stat().st_size > 10_000


def test_grasp_file_json_and_toml(tmp_path, capsys):
    f = tmp_path / "g.json"
    f.write_text(json.dumps(PAPER_GRASP))
    assert main(["grasp", str(f)]) == 0
    out = capsys.readouterr().out
    assert "d* = 0.3" in out and "successful" in out
    toml = tmp_path / "g.toml"
    rows = "\n".join(f"  {r}," for r in PAPER_GRASP["J"])
    toml.write_text(
        "mu = 0.25\nmu_t = 0.5\nF = [0, 1, 1, 0, 0, 0]\ntau_min = -5\ntau_max = 5\n"
        f"J = [\n{rows}\n]\n"
        '[[contacts]]\nposition = [0, -1, 0]\nnormal = [0, 1, 0]\nmodel = "soft"\n'
        '[[contacts]]\nposition = [0, 1, 0]\nnormal = [0, -1, 0]\nmodel = "soft"\n'
    )
    # With normals only, the tangent frames differ from the paper's, so J must be rebuilt for
    # them; here we only need the file to parse and the answer to match HiGHS on the same input.
    assert main(["grasp", str(toml)]) in (0, 1)
    out = capsys.readouterr().out
    from kerrjax._grasp.grasp_file import load_grasp

    g = load_grasp(toml)
    W = kj.grasp_matrix(g["positions"], g["frames"], g["model"])
    A, P = kj.stack_constraints(
        kj.friction_constraints(g["model"], g["mu"], g["mu_t"]),
        kj.torque_constraints(g["J"], g["tau_min"], g["tau_max"]),
    )
    d_ref = margin_lp_highs(W, g["F"], A, P)[0]
    d_out = float(re.search(r"d\* = (\S+)", out).group(1))
    np.testing.assert_allclose(d_out, d_ref, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda g: g.pop("F"), "F"),
        (lambda g: g.update(F=[0, 1]), "F"),
        (lambda g: g.update(mu="high"), "mu"),
        (lambda g: g["contacts"][1].update(model="sticky"), r"contacts\[1\].model"),
        (lambda g: g["contacts"][0].pop("position"), r"contacts\[0\].position"),
        (
            lambda g: g["contacts"][0].update(frame=[[1, 0, 0], [1, 0, 0], [0, 0, 1]]),
            r"contacts\[0\].frame",
        ),
        (lambda g: g.update(J=[[1, 2]]), "J"),
        (lambda g: g.pop("tau_max"), "tau_max"),
        (lambda g: g.update(contacts=[]), "contacts"),
        (lambda g: g.update(facets=2), "facets"),
        (lambda g: g.update(facets=3.5), "facets"),
        (lambda g: g["contacts"][0].update(model=5), r"contacts\[0\].model"),
        (lambda g: g.update(mu=-0.1), "mu"),
        (lambda g: g.update(mu_t=True), "mu_t"),
        (lambda g: g.update(normal_max=-1), "normal_max"),
        (lambda g: g.update(normal_maximum=10), "normal_maximum"),
        (lambda g: g.pop("J"), "J"),  # tau limits without a Jacobian
    ],
)
def test_malformed_grasp_file(tmp_path, capsys, mutate, field):
    g = json.loads(json.dumps(PAPER_GRASP))
    mutate(g)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(g))
    assert main(["grasp", str(f)]) == 2
    err = capsys.readouterr().err
    assert re.search("`" + field + "` must be", err), err


def test_unparsable_file(tmp_path, capsys):
    f = tmp_path / "bad.json"
    f.write_text("{not json")
    assert main(["grasp", str(f)]) == 2
    assert "`FILE` must be valid JSON" in capsys.readouterr().err
    assert main(["grasp", str(tmp_path / "missing.json")]) == 2
    f.write_bytes(b"\xff\xfe{")
    assert main(["grasp", str(f)]) == 2
    assert "`FILE` must be a readable UTF-8" in capsys.readouterr().err


def test_readme_section_1_example_runs():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Internal grasp forces")[1].split("```python")[1].split("```")[0]
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    np.testing.assert_allclose(namespace["sol"].d, 0.3, rtol=1e-9)
    assert namespace["grad_P"].shape == (22,)


def test_out_folder_is_honoured_before_and_after_the_subcommand():
    from kerrjax._cli.main import _parse

    assert _parse(["--out", "X", "workspace"]).out == "X"
    assert _parse(["workspace", "--out", "Y"]).out == "Y"
    assert _parse(["roll"]).out == "kerrjax-out"
    assert _parse([]).out == "kerrjax-out"


def test_polygon_figure_draws_and_labels_every_lambda_row(tmp_path):
    plot = pytest.importorskip("kerrjax.plot")
    ex = kj.paper_example()
    sol = kj.internal_forces(ex.W, ex.F, ex.A, ex.P, N=ex.N)
    AN, b = np.asarray(ex.A @ ex.N), np.asarray(ex.P - ex.A @ sol.C_p)
    fig = plot.constraint_polygon_figure(AN, b, sol.lam, labels=ex.labels, path=tmp_path / "f.png")
    legend = " ".join(t.get_text() for t in fig.axes[0].get_legend().get_texts())
    live = np.linalg.norm(AN, axis=1) > 1e-12
    for lab, is_live in zip(ex.labels, live, strict=True):
        assert (lab in legend) == bool(is_live), lab
    # one drawn line per distinct (normalized) row, λ* marked
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() != "λ*"]
    keys = {tuple(np.round(np.r_[g, h] / np.linalg.norm(g), 9)) for g, h in zip(AN[live], b[live])}
    assert len(lines) == len(keys)
    with pytest.raises(ValueError, match="labels"):
        plot.constraint_polygon_figure(AN, b, labels=ex.labels[:-1])
    with pytest.raises(ValueError, match="`b` must have shape"):
        plot.constraint_polygon_figure(AN, b[:-1])
    plot.pyplot().close("all")
