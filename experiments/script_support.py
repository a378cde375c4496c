"""What the experiments/ scripts share: reading their run files (one JSON object a line), a
bad one refused in one line (CLIError) naming what is wrong, as the `patrol` command refuses
bad input. The scripts end through
`patrol_sim.cli.run_reporting`, which turns these errors into one line and exit status 2."""

from __future__ import annotations

import json
from pathlib import Path

from patrol_sim.cli import CLIError


def read_run_lines(path, fields=()) -> list[dict]:
    """The runs of a run file, each line a JSON object with every field of `fields`; a file
    that is missing, unreadable, empty or not such lines is refused."""
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError:
        raise CLIError(f"{path}: not a run file (not text)") from None
    except OSError as exc:
        raise CLIError(f"cannot read {path}: {exc.strerror or exc}") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict):
            raise CLIError(f"{path}: line {number} is not a run (a JSON object): not a run file?")
        missing = next((key for key in fields if key not in row), None)
        if missing is not None:
            raise CLIError(f"{path}: line {number}: a run has no '{missing}' field")
        rows.append(row)
    if not rows:
        raise CLIError(f"{path}: no runs in it")
    return rows

