"""The formation plot tool: writes its PNG; bad input is one line and exit code 2."""

from __future__ import annotations

import subprocess
import sys

from tools import formation_plot


def test_writes_a_png(tmp_path):
    out = tmp_path / "formation.png"
    assert formation_plot.main(["--out", str(out), "--at", "0,20"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_formation_file_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[shapes.a]\n1 = [-0.7, 0.9]\n[[schedule]]\nshape = "a"\n')
    assert formation_plot.main(["--formation", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {bad}") and "radius of curvature" in err
    assert len(err.splitlines()) == 1


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert formation_plot.main(["--at", "zero", "--out", str(tmp_path / "x.png")]) == 2
    assert formation_plot.main(["--path", str(tmp_path / "missing.csv")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_runs_as_a_module_without_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "tools.formation_plot", "--fleet", str(tmp_path / "none.toml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "file not found" in result.stderr
