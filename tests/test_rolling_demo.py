"""``kerrjax roll`` (through the CLI entry point) runs the demo, reports rolling (equal path
lengths) and writes its figure."""

import re

from kerrjax._cli import main


def test_roll_command_runs_demo_and_writes_figure(tmp_path, capsys):
    assert main(["roll", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "result: successful" in out
    arc_t, arc_o = map(float, re.search(r"tip / object: (\S+) / (\S+)", out).groups())
    assert arc_t > 0.1 and abs(arc_t - arc_o) <= 2e-4  # printed to 4 decimals
    assert (tmp_path / "rolling.png").stat().st_size > 10_000
