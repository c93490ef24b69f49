"""Stored programs (issue 17, item 4): the `kerrjax` command keeps its largest programs as
exported StableHLO, so that a later process runs them without tracing them again."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kerrjax as kj
from kerrjax._core import stored
from kerrjax._core.results import code_of, result_from_code
from kerrjax._core.stored import stored_call, stored_programs

TRACES = []


def _new_fn():
    """A new function each time, as in a new process (JAX caches traces per function)."""

    def fn(x, y):
        TRACES.append(x.shape)  # runs once per trace
        return {"s": jnp.sin(x) @ y, "parts": (jnp.linalg.norm(x), [jnp.cumsum(y)])}

    return fn


def _expected(x, y):
    return {"s": np.sin(x) @ y, "parts": (np.linalg.norm(x), [np.cumsum(y)])}


def _close(a, b, rtol=1e-13):
    jax.tree_util.tree_map(lambda u, v: np.testing.assert_allclose(u, v, rtol=rtol), a, b)


@pytest.fixture
def fresh(monkeypatch):
    """A new process's memory: no program loaded yet."""
    monkeypatch.setattr(stored, "_LOADED", {})
    TRACES.clear()


def _files(folder):
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


def test_outside_a_block_it_is_jit(tmp_path, fresh):
    x, y = jnp.arange(6.0).reshape(2, 3), jnp.ones(3)
    _close(stored_call("f", _new_fn(), x, y), _expected(x, y))
    assert len(TRACES) == 1


def test_a_later_process_runs_the_stored_program_without_tracing(tmp_path, fresh, monkeypatch):
    x, y = jnp.arange(6.0).reshape(2, 3), jnp.linspace(0, 1, 3)
    with stored_programs(tmp_path):
        _close(stored_call("f", _new_fn(), x, y), _expected(x, y))
        assert len(TRACES) == 1 and len(_files(tmp_path)) == 1
        monkeypatch.setattr(stored, "_LOADED", {})  # as in a new process
        x2 = x + 1.0  # other values, same shapes: the same program
        _close(stored_call("f", _new_fn(), x2, y), _expected(x2, y))
        assert len(TRACES) == 1  # loaded from its file, not traced
        # other shapes or dtypes are another program, in another file
        _close(stored_call("f", _new_fn(), x[:1], y), _expected(x[:1], y))
        _close(stored_call("f", _new_fn(), x.astype(jnp.float32), y), _expected(x, y), 1e-6)
        assert len(TRACES) == 3 and len(_files(tmp_path)) == 3
    assert not stored._FOLDER


def test_a_damaged_file_is_traced_again_and_rewritten(tmp_path, fresh, monkeypatch):
    x, y = jnp.ones((2, 3)), jnp.ones(3)
    with stored_programs(tmp_path):
        stored_call("f", _new_fn(), x, y)
        (path,) = tmp_path.iterdir()
        path.write_bytes(b"not a program")
        monkeypatch.setattr(stored, "_LOADED", {})
        _close(stored_call("f", _new_fn(), x, y), _expected(x, y))
        assert len(TRACES) == 2
        assert stored._load(path) is not None  # rewritten whole


def test_a_program_that_cannot_be_stored_still_runs(tmp_path, fresh, monkeypatch):
    """A host callback cannot be exported: the answer comes from `jax.jit`, and a marker
    file keeps later processes from exporting it again (one trace each, not two)."""

    def with_callback(x):
        TRACES.append(x.shape)
        return jax.pure_callback(np.cos, jax.ShapeDtypeStruct(x.shape, x.dtype), x) + 1.0

    x = jnp.linspace(0, 1, 4)
    with stored_programs(tmp_path):
        np.testing.assert_allclose(stored_call("cb", with_callback, x), np.cos(x) + 1.0)
        (marker,) = _files(tmp_path)
        assert marker.startswith("cb-") and marker.endswith(".unstorable")
        monkeypatch.setattr(stored, "_UNSTORABLE", set())  # as in a new process
        TRACES.clear()
        f = lambda x: with_callback(x)  # noqa: E731 (a new function: no cached trace)
        np.testing.assert_allclose(stored_call("cb", f, x), np.cos(x) + 1.0)
        assert len(TRACES) == 1 and _files(tmp_path) == [marker]


def test_the_file_name_covers_what_changes_a_program(monkeypatch):
    a = (jnp.ones(3),)
    name = stored._file_name("f", a)
    assert name.startswith("f-") and name == stored._file_name("f", a)
    assert name != stored._file_name("g", a)
    assert name != stored._file_name("f", (jnp.ones(4),))
    monkeypatch.setattr(stored, "_source_digest", lambda: "another kerrjax")
    assert name != stored._file_name("f", a)


def test_result_items_round_trip_through_their_codes():
    for enum in (kj.GraspResults, kj.RollResults):
        for item in (enum.successful, enum.nonfinite):
            back = result_from_code(code_of(item), enum)
            assert bool(back == item) and enum[back] == enum[item]
    # and inside a program: the code is an int32 array
    code = jax.jit(lambda: code_of(kj.RollResults.singular))()
    assert code.dtype == jnp.int32
    assert bool(result_from_code(code, kj.RollResults) == kj.RollResults.singular)


def test_the_commands_fig2_example_from_a_stored_program(tmp_path, fresh, capsys, monkeypatch):
    """The Fig. 2 job of `kerrjax paper` gives the paper's answer (d* = 0.3, λ1 = 3.7√2)
    traced, and again from its stored program."""
    from kerrjax._cli.main import _grasp_job

    for _ in range(2):
        with stored_programs(tmp_path / "programs"):
            assert _grasp_job(tmp_path) == 0
        out = capsys.readouterr().out
        assert "d* = 0.300000" in out and "result: successful" in out
        assert f"lambda* = [{3.7 * np.sqrt(2.0):.4f}" in out.replace("[ ", "[")
        monkeypatch.setattr(stored, "_LOADED", {})
    assert [n.split("-")[0] for n in _files(tmp_path / "programs")] == ["fig2_forces"]


def test_a_keyed_kernel_is_stored_inside_a_block_only(tmp_path, fresh, monkeypatch):
    """`fast_jit(fn, key=...)`: an eager call in a block runs the stored program (traced once:
    a new function object with the same key, as in a new process, is not traced); the key is
    part of the file name; outside a block, or under a trace, it is a plain jit."""
    from kerrjax._core.compile import fast_jit

    x, y = jnp.arange(6.0).reshape(2, 3), jnp.ones(3)
    with stored_programs(tmp_path):
        _close(fast_jit(_new_fn(), key=("k", 1))(x, y), _expected(x, y))
        monkeypatch.setattr(stored, "_LOADED", {})
        _close(fast_jit(_new_fn(), key=("k", 1))(x, y), _expected(x, y))
        assert len(TRACES) == 1 and len(_files(tmp_path)) == 1
        fast_jit(_new_fn(), key=("k", 2))(x, y)  # another configuration: another program
        assert len(TRACES) == 2 and len(_files(tmp_path)) == 2
        jax.jit(lambda a: fast_jit(_new_fn(), key=("k", 3))(a, y)["s"])(x)  # traced: not stored
        assert len(_files(tmp_path)) == 2
    fast_jit(_new_fn(), key=("k", 4))(x, y)
    assert len(_files(tmp_path)) == 2


def test_the_spatial_kernels_from_stored_programs(tmp_path, fresh, monkeypatch):
    """The spatial margin, labels and orientation range (kernels keyed by their optimizer and
    grid sizes) give the same answers from stored programs as traced."""
    c = jnp.array([[1.0, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]])
    hand = kj.SpatialHand(c, jnp.full(3, 1.2), 0.3 * c)
    pts = np.random.default_rng(2).uniform(-0.6, 0.6, (5, 3))

    def run():
        return (
            kj.spatial_workspace_margin(pts, hand),
            kj.spatial_boundary_labels(pts, hand)[2],
            kj.spatial_orientation_range(pts, hand, n_rotations=64, n_axes=4, n_angles=6),
        )

    plain = run()
    for _ in range(2):  # stored, then loaded
        with stored_programs(tmp_path):
            _close(run(), plain, 1e-12)
        monkeypatch.setattr(stored, "_LOADED", {})
    names = {n.split("-")[0] for n in _files(tmp_path)}
    assert len(names) == 3, names
