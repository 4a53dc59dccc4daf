"""Batches of randomised trials: one row of results per (object, trial), run in workers.

Trial k of object o runs the scenario with the object set to o and pose draw k of its
randomisation (seed ``seed``), without Meshcat or recording, so a batch is reproducible from
(scenario, objects, trials, seed) whatever the number of workers. A simulation that fails
(for example diverges to NaN) is a failed trial carrying its error: one bad episode never
loses the rest of a batch.
"""

import copy
import hashlib
import json
from contextlib import closing
from pathlib import Path
from typing import List, Sequence

from tqdm import tqdm

from hybrid_ctrl.episode import run_episode
from pydrake.common.yaml import yaml_dump_typed

from hybrid_ctrl.parallel import Backend, as_completed, parallel_map
from hybrid_ctrl.scenario import Scenario
from plant.jsonio import strict
from plant.objects import load_catalog

TRIAL_KEYS = ("object", "label_class", "trial", "success", "off_desk", "palm_distance", "orientation_error_deg",
              "peak_total_normal_force", "final_total_normal_force", "peak_taxel_normal_force", "compression_peak_mm",
              "compression_final_mm", "lift", "initial_pose", "final_pose", "real_time_factor", "peak_all_contact_force",
              "safety_total_limit", "safety_max_force_ratio", "safety_clamped_fraction", "safety_excursions",
              "traces", "pull", "label_estimate")
# traces: 10 Hz force and compression (hybrid_ctrl.summary.traces); pull: the summary's pull block
# (hybrid_ctrl.summary.pull_summary), None without a pull; label_estimate: the summary's block of a
# labels: estimated run (hybrid_ctrl.summary.label_estimate_summary), None with given labels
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


def partial_path(path: Path | str) -> Path:
    """Where a batch whose report goes to ``path`` keeps its finished trials until the report is
    written: ``<path>.partial.jsonl``, one finished trial a line."""
    path = Path(path)
    return path.with_name(path.name + ".partial.jsonl")


# Bumped by a change that alters what a trial of an unchanged scenario does (a new default with
# another behaviour, e.g. ExpertConfig.thumb_axis_weight, turn_yaw, force_ceiling,
# squeeze_tolerance, hover_clearance): finished trials of older code are run again.
TRIAL_BEHAVIOUR_VERSION = 4


def task_key(task) -> str:
    """A trial's identity: its scenario's fields that differ from the defaults (as YAML; seed and
    object included), its index and :data:`TRIAL_BEHAVIOUR_VERSION`. A field a later version adds,
    left at a default that keeps the old behaviour, keeps the key, so finished trials stay valid
    across such versions; any changed value is a new key."""
    scenario, trial = task
    text = yaml_dump_typed(scenario, defaults=Scenario())
    return hashlib.sha256(repr((text, trial, TRIAL_BEHAVIOUR_VERSION)).encode()).hexdigest()[:32]


def _read_partial(path: Path) -> dict:
    """The finished trials of an earlier, interrupted run (``key -> row``); a line cut short by
    the interrupt, or one that is not a trial, is ignored (that trial runs again)."""
    done = {}
    if not path.is_file():
        return done
    for line in path.read_text(errors="replace").splitlines():
        try:
            entry = json.loads(line)
            done[str(entry["key"])] = dict(entry["row"])
        except (ValueError, KeyError, TypeError):
            continue
    return done


def run_trials(scenario: Scenario, objects: Sequence[str], trials: int, seed: int, backend: Backend | int = 1,
               progress: bool = False, desc: str = "trials", partial: Path | str | None = None) -> List[dict]:
    """Rows of ``trials`` trials per object, in (object, trial) order, run on ``backend`` (a
    :class:`hybrid_ctrl.parallel.Backend`, or a number of local worker processes).

    ``partial``: a file (:func:`partial_path`) that every finished trial is appended to as it
    finishes; trials it already holds (same scenario, seed, object and index) are taken from it
    and not run again, so a batch interrupted by Ctrl-C, SIGTERM or a crash resumes where it
    stopped, with the same rows."""
    tasks = [(trial_scenario(scenario, name, seed), k) for name in objects for k in range(trials)]
    if partial is None:
        return parallel_map(run_trial, tasks, backend, progress, desc, "trial")
    partial = Path(partial)
    keys = [task_key(task) for task in tasks]
    done = _read_partial(partial)
    rows: List = [done.get(key) for key in keys]
    todo = [i for i, row in enumerate(rows) if row is None]
    partial.parent.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="trial",
              disable=not progress) as bar, open(partial, "a") as log, \
            closing(as_completed(run_trial, [tasks[i] for i in todo], backend)) as finished:
        for j, row in finished:
            index = todo[j]
            rows[index] = row
            log.write(json.dumps({"key": keys[index], "row": strict(row)}, allow_nan=False) + "\n")
            log.flush()
            bar.update()
    return rows


def finished_in_partial(partial: Path | str) -> int:
    """How many finished trials ``partial`` holds."""
    return len(_read_partial(Path(partial)))


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple:
    """The Wilson score interval of a success rate (95 % at the default ``z``)::

        (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n),  p = successes / trials

    (0, 1) for no trials."""
    if trials <= 0:
        return (0.0, 1.0)
    p, n = successes / trials, float(trials)
    centre, half = p + z * z / (2 * n), z * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return (max(0.0, (centre - half) / (1 + z * z / n)), min(1.0, (centre + half) / (1 + z * z / n)))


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
