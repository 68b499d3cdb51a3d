"""Plots (`ksyn_runtime.plots`): PNGs without pyplot state; without matplotlib, a one-line hint naming the extra."""

from __future__ import annotations

import sys

import pytest

from ksyn_runtime import plots
from ksyn_runtime.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def _confusion_result() -> dict:
    return {"confusion": [[1.0, 0.0, 0.0], [0.25, 0.75, 0.0]], "columns": ["a", "b", "unknown"], "rows": ["a", "b"],
            "per_class_accuracy": {"a": 1.0, "b": 0.75}, "accuracy": 0.875, "n": 8}


def test_figures_are_pngs_and_leave_pyplot_alone(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib
    import matplotlib.pyplot as plt

    backend = matplotlib.get_backend()
    figures = plt.get_fignums()
    plots.confusion_matrix(_confusion_result(), str(tmp_path / "c.png"))
    result = {"components": [1, 2], "methods": {"kernelized": {"nse": [0.2, 0.1], "pa": [0.8, 0.9]},
                                                "manipulation": {"nse": [0.4, 0.3], "pa": [0.5, 0.6]}},
              "ceiling": {"nse": 0.05, "pa": 0.95}}
    plots.synergy_comparison(result, str(tmp_path / "s.png"))
    assert (tmp_path / "c.png").read_bytes()[:8] == PNG and (tmp_path / "s.png").read_bytes()[:8] == PNG
    assert matplotlib.get_backend() == backend and plt.get_fignums() == figures   # no pyplot state touched
    with pytest.raises(plots.UserInputError, match="cannot write the plot"):
        plots.confusion_matrix(_confusion_result(), str(tmp_path / "missing" / "c.png"))


@pytest.fixture
def no_matplotlib(monkeypatch):
    """Make `import matplotlib` fail as on a machine without the `[plot]` extra."""
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)


def test_without_matplotlib_the_error_names_the_extra(no_matplotlib, tmp_path, capsys):
    with pytest.raises(plots.UserInputError, match=r"--plot needs matplotlib, which is not installed: "
                                                   r"pip install 'ksyn\[plot\]'"):
        plots.confusion_matrix(_confusion_result(), str(tmp_path / "c.png"))
    # the commands say so before any work (no demonstrations rendered, no model read)
    assert main(["bench", "synergies", "--plot", str(tmp_path / "f.png")]) == 2
    assert main(["eval", "perception", str(tmp_path / "absent.npz"), "--plot", str(tmp_path / "c.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("needs matplotlib" in line and "ksyn[plot]" in line for line in err)
    assert not list(tmp_path.iterdir())
