"""The walk-through of examples/README.md, command by command."""

import shlex
import shutil
from pathlib import Path

import pandas as pd

from invcal.cli import main

ROOT = Path(__file__).resolve().parents[1]


def walkthrough_commands():
    text = (ROOT / "examples" / "README.md").read_text()
    block = text.split("```bash", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.startswith(".venv/bin/invcal ")]


def test_walkthrough_runs(tmp_path, monkeypatch):
    shutil.copytree(ROOT / "examples" / "data", tmp_path / "examples" / "data")
    monkeypatch.chdir(tmp_path)
    commands = walkthrough_commands()
    assert len(commands) == 7
    for line in commands:
        assert main(shlex.split(line)[1:]) == 0, line
    corrected = pd.read_csv("examples/out/corrected.csv")
    assert len(corrected) == 24 and corrected.status.isin(["ok", "converged"]).all()
    evaluation = pd.read_csv("examples/out/evaluation/evaluation.csv")
    # the README says "about 0.02 mm and 0.01°, against 4-5 mm before"
    assert evaluation.position_error_mm.mean() < 0.04
    assert evaluation.orientation_error_deg.mean() < 0.03
    assert Path("examples/out/puma560_calibrated.urdf").read_text().startswith("<?xml")
