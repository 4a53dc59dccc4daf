"""The paper's numbers (``data/paper.yaml``), read once into typed dataclasses.

The report sets each of our tables beside these; they live in the data file, not in code, so a
correction is an edit of that file. Validated on load: every Table II object is a catalog
object, counts are 0 <= successes <= trials.
"""

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Optional

from plant.config import ConfigError, load_typed
from plant.objects import load_catalog

PAPER_FILE = Path(__file__).with_name("data") / "paper.yaml"


@dataclass
class ModelResult:
    model: str = ""
    successes: int = 0
    trials: int = 0
    note: str = ""


@dataclass
class ObjectResult:
    object: str = ""
    paper_name: str = ""
    successes: int = 0
    trials: int = 0


@dataclass
class Count:
    successes: int = 0
    trials: int = 0

    @property
    def rate(self) -> float:
        return self.successes / self.trials


@dataclass
class PaperNumbers:
    source: str = ""
    table_1: List[ModelResult] = field(default_factory=list)
    table_2: List[ObjectResult] = field(default_factory=list)
    table_2_total: Count = field(default_factory=Count)
    claims: Dict[str, str] = field(default_factory=dict)

    def table_2_of(self, name: str) -> Optional[ObjectResult]:
        return next((row for row in self.table_2 if row.object == name), None)

    def table_1_of(self, model: str) -> Optional[ModelResult]:
        return next((row for row in self.table_1 if row.model == model), None)


def _check_count(source: str, key: str, successes: int, trials: int) -> None:
    if not (trials > 0 and 0 <= successes <= trials):
        raise ConfigError(source, key, f"expected 0 <= successes <= trials and trials > 0, got {successes}/{trials}")


@lru_cache(maxsize=4)
def load_paper(path=PAPER_FILE) -> PaperNumbers:
    """The paper's numbers from ``path`` (default: the shipped ``data/paper.yaml``)."""
    source = str(path)
    numbers = load_typed(path, PaperNumbers)
    known = set(load_catalog().objects)
    for k, row in enumerate(numbers.table_2):
        if row.object not in known:
            raise ConfigError(source, f"table_2[{k}].object", f"no catalog object named {row.object!r}")
        _check_count(source, f"table_2[{k}]", row.successes, row.trials)
    for k, row in enumerate(numbers.table_1):
        _check_count(source, f"table_1[{k}]", row.successes, row.trials)
    _check_count(source, "table_2_total", numbers.table_2_total.successes, numbers.table_2_total.trials)
    return numbers
