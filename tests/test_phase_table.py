"""scripts/phase_table.py: the README's phase line and table from sweeps' manifests, and a
one-line error for a manifest without an ended session."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "phase_table.py"
spec = importlib.util.spec_from_file_location("phase_table", SCRIPT)
phase_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(phase_table)

PHASES = {"gbuffers": 0.12, "references": 0.1, "shading": 1.94, "metrics": 1.6, "images": 1.21,
          "images_background": 1.34, "reports": 2.6}


def _manifest(root: Path, name: str, sessions: object) -> None:
    folder = root / "results" / name
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({"name": name, "sessions": sessions}))


def test_the_line_and_a_row_per_config(tmp_path: Path, monkeypatch, capsys) -> None:
    _manifest(tmp_path, "quick", [{"phases": {}, "wall_s": 1.0, "runs_done": 1},
                                  {"phases": PHASES, "wall_s": 7.8, "runs_done": 36}])
    _manifest(tmp_path, "ggx", [{"phases": {"shading": 1.6, "metrics": 3.4}, "wall_s": 9.5, "runs_done": 40}])
    monkeypatch.setattr(phase_table, "ROOT", tmp_path)
    phase_table.main(["quick", "ggx"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == ("time: 7.8 s: G-buffers 0.1 s, references 0.1 s, shading and timing 1.9 s, metrics 1.6 s, "
                        "images 1.2 s (+1.3 s in the background), tables and plots 2.6 s, other 0.2 s")
    assert lines[-2] == "| quick | 36 | 7.8 s | 0.1 | 0.1 | 1.9 | 1.6 | 1.2 (+1.3) | 2.6 |"  # its last session
    assert lines[-1] == "| ggx | 40 | 9.5 s | 0.0 | 0.0 | 1.6 | 3.4 | 0.0 | 0.0 |"


@pytest.mark.parametrize("sessions", [[], {"a": 1}, [{"phases": None, "wall_s": 1, "runs_done": 1}],
                                      [{"phases": {"metrics": "x"}, "wall_s": 1, "runs_done": 1}],
                                      [{"phases": {}, "runs_done": 1}]])
def test_a_manifest_without_an_ended_session_is_one_line(tmp_path: Path, monkeypatch, sessions) -> None:
    _manifest(tmp_path, "quick", sessions)
    monkeypatch.setattr(phase_table, "ROOT", tmp_path)
    with pytest.raises(SystemExit, match=r"phase_table: .*quick/manifest.json: no ended session"):
        phase_table.main(["quick"])


def test_a_missing_or_broken_manifest_is_one_line(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(phase_table, "ROOT", tmp_path)
    with pytest.raises(SystemExit, match=r"does not exist \(run `shadelab run configs/nope.yaml` first\)"):
        phase_table.main(["nope"])
    (tmp_path / "results" / "bad").mkdir(parents=True)
    (tmp_path / "results" / "bad" / "manifest.json").write_text("{")
    with pytest.raises(SystemExit, match=r"bad/manifest.json: not readable as JSON"):
        phase_table.main(["bad"])
