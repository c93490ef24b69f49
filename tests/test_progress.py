"""Progress of long work (issue 17, item 3): the `progress=` option.

Each supported function, on a tiny problem, with `progress=callable` (the callback sees `done`
increase up to `total`) and with progress off (the same answer, bit for bit); `progress=True`
writes a tqdm bar to standard error; under `jax.jit` nothing is reported. Kept fast (the CI
suite is near its time limit): the smallest grids, optimizers and step counts, and shapes shared
between the calls so that each program compiles once.
"""

import jax
import numpy as np
import pytest

import kerrjax as kj
from kerrjax._core.progress import check_progress, eager, progress_bar

ANG = np.arange(3) * 2 * np.pi / 3
RING = np.stack([np.cos(ANG), np.sin(ANG), 0 * ANG], 1)
HAND = kj.SpatialHand(1.5 * RING, np.ones(3), RING)
OPT = kj.MarginOptimizer(n_seeds=16, n_starts=1, n_iter=4, n_newton=2)
DESIGN = dict(n_contacts=3, mu=0.5, f_max=1.0, key=jax.random.key(0), n_starts=2, steps=4)


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, done, total):
        self.calls.append((done, total))


def check_calls(calls):
    """`done` increases strictly and ends at the final `total`; `done <= total` throughout."""
    assert calls, "the callback was never called"
    done = [d for d, _ in calls]
    assert all(b > a for a, b in zip(done, done[1:], strict=False)), calls
    assert all(d <= t for d, t in calls), calls
    assert calls[-1][0] == calls[-1][1], calls


def same(a, b):
    """Every leaf equal, bit for bit (NaN where NaN)."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def design(**kw):
    return kj.design_grasp(kj.Sphere(1.0), "point", None, **DESIGN, **kw)


def test_spatial_workspace_progress():
    rec = Recorder()
    on = kj.spatial_workspace(HAND, resolution=6, optimizer=OPT, progress=rec)
    off = kj.spatial_workspace(HAND, resolution=6, optimizer=OPT, progress=False)
    check_calls(rec.calls)
    # (the coarse passes and the fine grid: every solved point counted once)
    assert rec.calls[-1][1] >= on.n_exact
    same(on, off)


def dexterous(progress):
    return kj.spatial_dexterous_workspace(
        HAND, resolution=6, n_rotations=64, n_axes=4, n_angles=8, chunk=256, optimizer=OPT,
        progress=progress,
    )  # fmt: skip


def test_spatial_dexterous_workspace_progress():
    rec = Recorder()
    on = dexterous(rec)
    off = dexterous(None)
    check_calls(rec.calls)
    assert rec.calls[-1][1] >= int(on.member.sum())
    same(on, off)


def test_design_grasp_progress():
    rec = Recorder()
    on = design(progress=rec)
    off = design(progress=False)
    assert rec.calls == [(k, 4) for k in range(1, 5)]
    same(on, off)


def test_progress_true_writes_a_tqdm_bar(capsys):
    design(progress=True)  # (compiled by the test above)
    err = capsys.readouterr().err
    assert "design_grasp" in err and "4/4" in err, err


def test_auto_is_quiet_when_stderr_is_not_a_terminal(capsys):
    rec = []
    with progress_bar("auto", 2, "quiet") as bar:  # (pytest captures stderr: not a tty)
        bar.update(2)
        rec.append(bar.done)
    assert rec == [2]
    assert capsys.readouterr().err == ""


def test_no_progress_under_jit():
    rec = Recorder()
    sphere = kj.Sphere(1.0)

    @jax.jit
    def run(key):  # (the key is traced: one compiled loop, and nothing reported)
        return kj.design_grasp(sphere, "point", None, **{**DESIGN, "key": key}, progress=rec)

    q = run(DESIGN["key"]).quality
    assert rec.calls == []
    assert np.isfinite(float(q))
    assert not jax.jit(lambda x: eager(x) * 1.0)(1.0)
    assert eager(np.ones(2))


@pytest.mark.parametrize("bad", ["yes", 1, 0.5, np.array(True)])
def test_bad_progress_values(bad):
    with pytest.raises(ValueError, match="`progress`"):
        check_progress(bad)
