"""`kerrjax design FILE`: the shipped examples' format, one small design end to end (its printed
quality recomputed from its printed contacts), the errors of malformed files (each before
anything is optimized) and `kerrjax.plot.grasp_plot`."""

import contextlib
import copy
import io
import json
import os
import pathlib
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import kerrjax as kj
from kerrjax._cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "experiments" / "designs"
EXAMPLE = DESIGNS / "ellipsoid.toml"


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _example() -> dict:
    return tomllib.loads(EXAMPLE.read_text())


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """The shipped example with a small optimizer (8 starts x 30 steps), run once, as JSON,
    with its progress bar on (on stderr, which is not a terminal here)."""
    folder = tmp_path_factory.mktemp("design")
    data = _example()
    data["optimizer"] = {"starts": 8, "steps": 30, "seed": 1}
    path = folder / "small.json"
    path.write_text(json.dumps(data))
    rc, out, err = _run(["design", str(path), "--out", str(folder / "out"), "--progress", "on"])
    return dict(rc=rc, out=out, err=err, folder=folder, data=data)


def _printed_design(out: str):
    quality = float(re.search(r"^quality = (\S+)", out, re.M).group(1))
    rows = re.findall(r"^\s+(\d+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+\[([^\]]*)\]", out, re.M)
    uv = np.array([[float(u), float(v)] for _, u, v, _ in rows])
    pos = np.array([[float(x) for x in p.split()] for *_, p in rows])
    d = [float(x) for x in re.findall(r"^\s+\d+\s+(-?\d+\.\d{6})\s+\w", out, re.M)]
    return quality, uv, pos, np.array(d)


@pytest.mark.xdist_group("cli_design_run")  # one worker runs the shared design
def test_small_design_runs_and_writes_its_figure(small_run):
    assert small_run["rc"] == 0, small_run["out"] + small_run["err"]
    # stderr holds the tqdm bar of the optimizer's steps, ending full, and nothing else
    bar = small_run["err"].replace("\r", "\n").strip().splitlines()
    assert bar and all(line.startswith("design_grasp") for line in bar), bar
    assert "100%" in bar[-1], bar
    out = small_run["out"]
    assert "feasible: yes" in out and "runtime:" in out
    assert (small_run["folder"] / "out" / "design.png").stat().st_size > 10_000


@pytest.mark.xdist_group("cli_design_run")  # one worker runs the shared design
def test_printed_quality_is_the_quality_of_the_printed_contacts(small_run):
    quality, uv, pos, d = _printed_design(small_run["out"])
    data = small_run["data"]
    c = data["contacts"]
    assert uv.shape == (c["count"], 2) and d.shape == (len(data["tasks"]),)
    surface = kj.Ellipsoid(np.array(data["object"]["semi_axes"]))
    positions, frames = kj.surface_contacts(surface, uv)
    np.testing.assert_allclose(positions, pos, atol=1e-4)
    F = np.array([t["wrench"] for t in data["tasks"]], float)
    q = kj.grasp_quality(
        positions, frames, c["model"], F, mu=c["mu"], mu_t=c["mu_t"], f_max=c["f_max"],
        facets=c["facets"],
    )  # fmt: skip
    np.testing.assert_allclose(float(q.quality), quality, atol=1e-6)
    np.testing.assert_allclose(np.asarray(q.d), d, atol=2e-6)
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1)[np.triu_indices(3, 1)]
    assert np.all(gaps >= c["min_separation"] - 1e-9)


@pytest.mark.parametrize("path", sorted(DESIGNS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_examples_are_valid_and_modest(path):
    from kerrjax._cli.design_cmd import _build
    from kerrjax._cli.design_file import load_design

    spec = load_design(path)
    surface, hand, _, _ = _build(spec)
    assert callable(surface) and (hand is None) == (spec.hand_centers is None)
    assert spec.starts * spec.steps <= 32 * 100  # runs in well under a minute on 2 cores


@pytest.mark.parametrize(
    "obj",
    [
        {"surface": "sphere", "radius": 1.0},
        {"surface": "ellipsoid", "semi_axes": [1, 0.8, 0.6]},
        {"surface": "superellipsoid", "semi_axes": [1, 1, 1], "eps1": 0.5},
        {"surface": "cylinder", "radius": 0.5, "lower": [-3, -1], "upper": [3, 1]},
        {"surface": "torus", "major": 2, "minor": 0.5, "upper": [3.0, 3.0]},
    ],
    ids=lambda o: o["surface"],
)
def test_every_surface_kind_builds(tmp_path, obj):
    from kerrjax._cli.design_cmd import _build
    from kerrjax._cli.design_file import load_design

    g = _example()
    g["object"] = obj
    path = tmp_path / "g.json"
    path.write_text(json.dumps(g))
    spec = load_design(path)
    surface, _, bounds, _ = _build(spec)
    assert type(surface).__name__.lower() == obj["surface"]
    assert np.asarray(surface(np.array([0.3, 0.2]))).shape == (3,)
    if "lower" in obj or "upper" in obj:  # a box bounded on one side takes the default other
        lo, hi = bounds
        np.testing.assert_allclose(lo if "lower" in obj else hi, obj.get("lower", obj.get("upper")))
        assert np.all(lo < hi)
    else:
        assert bounds is None  # design_grasp's own box


def _mutations():
    def top(key, value):
        return lambda g: g.update({key: value})

    def sub(table, key, value):
        return lambda g: g[table].update({key: value})

    def task(i, key, value):
        return lambda g: g["tasks"][i].update({key: value})

    hand = {"centers": [[1.5, 0, 0], [0, 1.5, 0], [0, -1.5, 0]], "radii": [1, 1, 1]}
    return [
        (top("extra", 1), "extra"),
        (sub("contacts", "mu_tt", 0.1), "contacts.mu_tt"),
        (sub("object", "radius", 1.0), "object.radius"),
        (task(1, "torque", [0, 0, 1]), r"tasks\[1\].torque"),
        (sub("optimizer", "iterations", 5), "optimizer.iterations"),
        (top("hand", {**hand, "center": [0, 0, 0]}), "hand.center"),
        (sub("contacts", "mu", "0.5"), "contacts.mu"),
        (sub("contacts", "f_max", True), "contacts.f_max"),
        (task(0, "wrench", [0, 0, "-1", 0, 0, 0]), r"tasks\[0\].wrench"),
        (task(0, "wrench", [0, 0, -1]), r"tasks\[0\].wrench"),
        (sub("object", "surface", "cube"), "object.surface"),
        (sub("contacts", "mu", -0.5), "contacts.mu"),
        (sub("contacts", "mu", [0.5, 0.5]), "contacts.mu"),
        (sub("contacts", "f_max", 0), "contacts.f_max"),
        (sub("contacts", "count", 0), "contacts.count"),
        (sub("contacts", "count", "3"), "contacts.count"),
        (sub("contacts", "model", "sticky"), "contacts.model"),
        (sub("contacts", "model", ["soft", "point"]), "contacts.model"),
        (lambda g: g["contacts"].pop("mu_t"), "contacts.mu_t"),
        (sub("contacts", "facets", 2), "contacts.facets"),
        (sub("contacts", "cone", "round"), "contacts.cone"),
        (sub("object", "semi_axes", [1, 0.8]), "object.semi_axes"),
        (sub("object", "semi_axes", [1, -0.8, 0.6]), "object.semi_axes"),
        (sub("object", "lower", [0.0, 1.6]), "object.lower"),  # above the default upper
        (lambda g: g.pop("object"), "object"),
        (top("tasks", []), "tasks"),
        (top("hand", {**hand, "centers": [[0, 0, 0]]}), "hand.centers"),
        (top("hand", {**hand, "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}), "hand.rotation"),
        (top("hand", {**hand, "optimize_pose": "yes"}), "hand.optimize_pose"),
        (sub("optimizer", "starts", 0), "optimizer.starts"),
        (sub("optimizer", "learning_rate", -1), "optimizer.learning_rate"),
        (top("object", {"surface": "torus", "major": 1, "minor": 2}), "object.minor"),
    ]


@pytest.fixture
def no_optimization(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("design_grasp ran for a malformed file")

    monkeypatch.setattr(kj, "design_grasp", fail)


def _one_line_error(rc, out, err, field):
    assert rc == 2, out + err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert re.search("`" + field + "` must be", err), err


@pytest.mark.parametrize("mutate, field", _mutations(), ids=[f for _, f in _mutations()])
def test_malformed_design_file(tmp_path, no_optimization, mutate, field):
    g = copy.deepcopy(_example())
    mutate(g)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(g))
    _one_line_error(*_run(["design", str(path)]), field)


def test_malformed_toml_files(tmp_path, no_optimization):
    text = EXAMPLE.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("count = 3", "count = 3\nmu_tt = 0.1"))
    _one_line_error(*_run(["design", str(bad)]), "contacts.mu_tt")
    bad.write_text(text.replace('surface = "ellipsoid"', 'surface = "egg"'))
    _one_line_error(*_run(["design", str(bad)]), "object.surface")
    bad.write_text(text + "\n[contacts\n")
    _one_line_error(*_run(["design", str(bad)]), "FILE")
    _one_line_error(*_run(["design", str(tmp_path / "missing.toml")]), "FILE")


def test_malformed_file_from_the_console(tmp_path):
    # the installed entry point's path: a fresh interpreter, exit status 2, one line, no traceback
    g = _example()
    g["contacts"]["mu"] = -1
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(g))
    script = pathlib.Path(sys.executable).with_name("kerrjax")
    if not script.exists():
        pytest.skip("the `kerrjax` entry point is not installed beside this interpreter")
    p = subprocess.run([str(script), "design", str(path)], capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert "`contacts.mu` must be a number or a list of 3 numbers, each >= 0" in p.stderr


def test_fast_compile_leaves_a_users_flags_and_a_running_backend_alone(monkeypatch):
    from kerrjax._cli.design_cmd import _fast_compile

    monkeypatch.setenv("XLA_FLAGS", "--mine")
    _fast_compile()
    assert os.environ["XLA_FLAGS"] == "--mine"
    monkeypatch.delenv("XLA_FLAGS")
    kj.Sphere(1.0)(np.zeros(2)).block_until_ready()  # a backend runs: flags come too late
    _fast_compile()
    assert "XLA_FLAGS" not in os.environ


def _two_contacts():
    surface = kj.Sphere(1.0)
    uv = np.array([[0.0, 0.0], [np.pi, 0.0]])
    positions, frames = kj.surface_contacts(surface, uv)
    return surface, np.asarray(positions), np.asarray(frames)


def test_grasp_plot_draws_into_the_given_axes_and_returns_its_artists():
    matplotlib = pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    from kerrjax.plot import grasp_plot

    backend = matplotlib.get_backend()
    surface, positions, frames = _two_contacts()
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    C = np.array([0.1, 0.0, 1.0, 0.0, -0.1, 0.0, 1.0, 0.0])  # soft: (c_x, c_y, c_n, c_t)
    artists = grasp_plot(positions, frames, mu=0.5, forces=C, surface=surface, ax=ax)
    assert len(artists) >= 5 and all(a.axes is ax for a in artists)
    labels = {a.get_label() for a in artists}
    assert {"object", "contacts", "friction pyramids", "contact forces"} <= labels
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    assert buf.tell() > 10_000
    assert matplotlib.get_backend() == backend
    # without an axes: a new figure, through pyplot, on the backend in use
    plt = pytest.importorskip("matplotlib.pyplot")
    artists = grasp_plot(positions, frames, mu=[0.5, 0.3], facets=None, scale=0.5)
    assert artists[0].axes.name == "3d" and matplotlib.get_backend() == backend
    plt.close(artists[0].axes.figure)


def test_grasp_plot_forces_are_frame_times_components():
    from kerrjax.plot import _contact_forces, _pyramid_edges

    C = np.array([1.0, 2.0, 3.0, 9.0, 4.0, 5.0, 6.0, 7.0])  # soft, frictionless, point
    f = _contact_forces(C, ["soft", "frictionless", "point"], 3)
    np.testing.assert_allclose(f, [[1, 2, 3], [0, 0, 4], [5, 6, 7]])
    np.testing.assert_allclose(_contact_forces(np.arange(6.0), None, 2), [[0, 1, 2], [3, 4, 5]])
    # the inscribed pyramid's edges lie on the cone |c_t| = mu c_n; eq. 7's square outside it
    e = _pyramid_edges(0.5, 6)
    np.testing.assert_allclose(np.linalg.norm(e[:, :2], axis=1), 0.5 * e[:, 2])
    np.testing.assert_allclose(np.abs(_pyramid_edges(0.5, None)[:, :2]), 0.5)


def test_grasp_plot_rejects_bad_input():
    from matplotlib.figure import Figure

    from kerrjax.plot import grasp_plot

    _, positions, frames = _two_contacts()
    ax = Figure().add_subplot(projection="3d")
    with pytest.raises(ValueError, match="`frames` must have shape"):
        grasp_plot(positions, frames[:1], mu=0.5, ax=ax)
    with pytest.raises(ValueError, match="`forces` must have"):
        grasp_plot(positions, frames, mu=0.5, forces=np.ones(5), ax=ax)
    with pytest.raises(ValueError, match="`mu` must be"):
        grasp_plot(positions, frames, mu=-1.0, ax=ax)
