"""Locate the data files in ``rigs/`` (shipped beside ``solver/`` in the repo and the extension)."""

import json
from pathlib import Path
from typing import Any

RIGS_DIR = Path(__file__).resolve().parent.parent / "rigs"


def load_json(name: str) -> dict[str, Any]:
    """Load ``rigs/<name>`` as JSON."""
    with open(RIGS_DIR / name, encoding="utf-8") as f:
        return json.load(f)
