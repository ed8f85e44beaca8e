"""tools/reproduce_paper.py --plots: the paper's two figures as PNGs."""

from __future__ import annotations

from pathlib import Path
from helpers.tools import load_tool



tool = load_tool("reproduce_paper")


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_plots_writes_the_two_figures(tmp_path, capsys):
    directory = tmp_path / "figures"
    assert tool.main(["--runs", "1", "--jobs", "2", "--plots", str(directory)]) == 0
    out = capsys.readouterr().out
    assert "Noise sweep" in out  # the tables are still printed
    expected = (int(tool.PLOT_SIZE_IN[0] * tool.PLOT_DPI), int(tool.PLOT_SIZE_IN[1] * tool.PLOT_DPI))
    for name in (tool.NOISE_PLOT, tool.DISTANCE_PLOT):
        path = directory / name
        assert path.stat().st_size > 1000
        assert png_size(path) == expected == (700, 450)
        assert f"wrote {path}" in out
    assert sorted(p.name for p in directory.iterdir()) == sorted([tool.NOISE_PLOT, tool.DISTANCE_PLOT])
