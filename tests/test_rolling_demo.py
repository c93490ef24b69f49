"""``kerrjax roll`` (through the CLI entry point) runs the demo, reports rolling (equal path
lengths) and writes its figure."""

import re

import numpy as np

from kerrjax._cli import main
from kerrjax.io import load_trajectory


def test_roll_command_runs_demo_and_writes_figure(tmp_path, capsys):
    assert main(["roll", "--out", str(tmp_path), "--save"]) == 0
    out = capsys.readouterr().out
    assert "result: successful" in out
    arc_t, arc_o = map(float, re.search(r"tip / object: (\S+) / (\S+)", out).groups())
    assert arc_t > 0.1 and abs(arc_t - arc_o) <= 2e-4  # printed to 4 decimals
    assert (tmp_path / "rolling.png").stat().st_size > 10_000
    # --save: the trajectory as NPZ; its last joint angles are the ones printed
    traj = load_trajectory(tmp_path / "rolling_trajectory.npz")
    printed = re.search(r"joint angles at t = 2 s: \[([^\]]+)\]", out).group(1).split()
    np.testing.assert_allclose(traj["theta"][-1], [float(v) for v in printed], atol=1e-4)
    assert traj["theta"].shape == (201, 3) and traj["result_name"] == "successful"
