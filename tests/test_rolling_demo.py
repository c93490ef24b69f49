"""The ``kerrjax roll`` demo runs, reports rolling (equal path lengths) and writes its figure."""

from kerrjax._rolling_demo import demo


def test_demo_writes_figure(tmp_path, capsys):
    demo(tmp_path)
    out = capsys.readouterr().out
    assert "result: successful" in out
    assert (tmp_path / "rolling.png").stat().st_size > 10_000
