"""Where the shipped replica data set lives (source checkout or installed wheel)."""

from __future__ import annotations

from pathlib import Path

REPLICA_NAME = "replica"


def shipped_data_dir() -> Path:
    """Folder of the synthetic replica campaign shipped with the package."""
    package = Path(__file__).resolve().parent.parent  # src/granular_hammer
    candidates = [
        package / "data" / REPLICA_NAME,  # installed wheel (force-included)
        package.parent.parent / "data" / REPLICA_NAME,  # source checkout / editable install
        Path.cwd() / "data" / REPLICA_NAME,
    ]
    for candidate in candidates:
        if (candidate / "experiments.csv").is_file():
            return candidate
    raise FileNotFoundError(
        "the shipped data set was not found (looked in: "
        + ", ".join(str(c) for c in candidates) + "); pass DATA_DIR explicitly")
