"""Shipped scenarios (YAML) and the experiments that reproduce the paper."""
from pathlib import Path

SIMS_DIR = Path(__file__).resolve().parent


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario, by file stem (``default``) or file name."""
    stem = name[:-5] if name.endswith(".yaml") else name
    return SIMS_DIR / f"{stem}.yaml"
