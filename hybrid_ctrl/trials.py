"""Batches of randomised trials: one row of results per (object, trial), run in workers.

Trial k of object o runs the scenario with the object set to o and pose draw k of its
randomisation (seed ``seed``), without Meshcat or recording, so a batch is reproducible from
(scenario, objects, trials, seed) whatever the number of workers. A simulation that fails
(for example diverges to NaN) is a failed trial carrying its error: one bad episode never
loses the rest of a batch.
"""

import copy
from typing import List, Sequence

from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.parallel import Backend, parallel_map
from hybrid_ctrl.scenario import Scenario
from plant.objects import load_catalog

TRIAL_KEYS = ("object", "label_class", "trial", "success", "off_desk", "palm_distance", "orientation_error_deg",
              "peak_total_normal_force", "final_total_normal_force", "peak_taxel_normal_force", "compression_peak_mm",
              "compression_final_mm", "lift", "initial_pose", "final_pose", "real_time_factor", "peak_all_contact_force",
              "safety_total_limit", "safety_max_force_ratio", "safety_clamped_fraction", "safety_excursions")
LONG_EXCURSION_STEPS = 2  # an excursion over 1.1x the class limit lasting more than this many ticks is "long"


def trial_scenario(scenario: Scenario, object_name: str, seed: int) -> Scenario:
    """A copy of ``scenario`` for batch trials of ``object_name``: no Meshcat, no recording."""
    s = copy.deepcopy(scenario)
    s.station.object = object_name
    s.recording = False
    s.meshcat = False
    s.randomization.seed = seed
    return s


def run_trial(task) -> dict:
    """One trial's row (:data:`TRIAL_KEYS`) of ``task`` = (scenario, trial index)."""
    scenario, trial = task
    try:
        summary = run_episode(scenario, trial=trial)
    except RuntimeError as error:
        spec = load_catalog(scenario.station.catalog or None).get(scenario.station.object)
        row = {k: None for k in TRIAL_KEYS}
        row.update(object=spec.name, label_class=spec.label_class, trial=trial, success=False,
                   off_desk=False, safety_excursions=[], error=str(error).splitlines()[0][:300])
        return row
    return {k: summary.get(k) for k in TRIAL_KEYS}


def run_trials(scenario: Scenario, objects: Sequence[str], trials: int, seed: int, backend: Backend | int = 1,
               progress: bool = False, desc: str = "trials") -> List[dict]:
    """Rows of ``trials`` trials per object, in (object, trial) order, run on ``backend`` (a
    :class:`hybrid_ctrl.parallel.Backend`, or a number of local worker processes)."""
    tasks = [(trial_scenario(scenario, name, seed), k) for name in objects for k in range(trials)]
    return parallel_map(run_trial, tasks, backend, progress, desc, "trial")


def long_excursions(row: dict) -> int:
    """How many of a row's excursions over 1.1x the class limit last more than
    :data:`LONG_EXCURSION_STEPS` control ticks."""
    return sum(1 for e in row.get("safety_excursions") or [] if e["steps_over"] > LONG_EXCURSION_STEPS)


def mean_present(values):
    """Mean of the values that are not None (None if there are none)."""
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def max_present(values):
    """Largest of the values that are not None (None if there are none)."""
    values = [v for v in values if v is not None]
    return max(values) if values else None


def median_present(values):
    """Median of the values that are not None (None if there are none)."""
    values = sorted(v for v in values if v is not None)
    if not values:
        return None
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])
