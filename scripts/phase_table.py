"""The README's account of where each shipped sweep's time went, from the committed results:

    python scripts/phase_table.py quick density ... > phases.md

From the last session of each ``results/<name>/manifest.json`` (the one
``scripts/regenerate-results.sh`` ran): the first config's closing line of ``shadelab run``
(:func:`experiments.sweep.phases.phase_line`), then a table with one row per config: the runs it
computed, its wall time and the seconds of each phase, images with their background seconds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from experiments.sweep.phases import PHASES, phase_cells, phase_line

ROOT = Path(__file__).resolve().parent.parent


def last_session(path: Path) -> dict:
    """The last session of the manifest at ``path``; a clear error where there is none or it did not end."""
    if not path.is_file():
        config = f"configs/{path.parent.name}.yaml"
        raise SystemExit(f"phase_table: {path} does not exist (run `shadelab run {config}` first)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"phase_table: {path}: not readable as JSON ({exc})") from None
    sessions = manifest.get("sessions") if isinstance(manifest, dict) else None
    session = sessions[-1] if isinstance(sessions, list) and sessions else None
    ended = (isinstance(session, dict) and isinstance(session.get("phases"), dict)
             and all(isinstance(v, (int, float)) for v in session["phases"].values())
             and isinstance(session.get("wall_s"), (int, float)) and isinstance(session.get("runs_done"), int))
    if not ended:
        raise SystemExit(f"phase_table: {path}: no ended session (one with numbers for phases, runs_done, wall_s)")
    return session


def row(name: str, session: dict) -> str:
    cells = [name, str(session["runs_done"]), f"{session['wall_s']:.1f} s", *phase_cells(session["phases"])]
    return "| " + " | ".join(cells) + " |"


def main(names: list[str]) -> None:
    if not names:
        raise SystemExit(__doc__.strip().splitlines()[2].strip())
    sessions = {name: last_session(ROOT / "results" / name / "manifest.json") for name in names}
    first = sessions[names[0]]
    print(f"```\n{phase_line(first['phases'], first['wall_s'])}\n```\n")
    labels = [label.replace("images", "images (+ background)") for label in PHASES.values()]
    header = ["config", "runs", "sweep", *labels]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name, session in sessions.items():
        print(row(name, session))


if __name__ == "__main__":
    main(sys.argv[1:])
