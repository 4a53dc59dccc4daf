"""Episodes per second at 1 and 2 workers on the local and the Ray backend, printed as JSON.

    python benchmarks/scale.py [--objects sponge,purse] [--trials 4] [--duration 2]

Runs ``hybrid_ctrl.experiments.evaluate.evaluate`` (the command's pipeline: scenarios sent as
YAML, diagrams built in the workers) with the scripted controller on ``objects x trials``
episodes, once per configuration: local with 1 worker (in this process), local with 2 (a
spawned pool), then Ray with 1 and 2 tasks in flight on one local 2-CPU instance (loopback).

Start-up is measured apart from throughput. ``ray_start_s`` is ``ray.init``; ``ray_warmup_s``
two tasks that start the Ray workers and import what an episode needs (paid once per session:
the workers are kept). A local pool is started by every call, so its start
(``pool_start_s``: the same two tasks on a fresh pool of 2) is inside each local 2-worker call.
Per configuration: ``wall_s`` and ``episodes_per_s`` of the whole ``evaluate`` call, and
``episodes_per_s_running`` with the start-up that call paid taken out (the pool's for local
with 2 workers, none otherwise), which the goals are read on: Ray within 10 % of local at 2
workers, and 2 workers at least 1.7x one. Every configuration's per-trial results are checked
equal to the first's (wall-clock fields aside).
"""

import argparse
import json
import os
import platform
import time

from hybrid_ctrl.cli_args import integer, number
from hybrid_ctrl.experiments.evaluate import evaluate
from hybrid_ctrl.parallel import Backend, parallel_map, start_local_ray
from hybrid_ctrl.scenario import load_scenario
from sims import scenario_path

WALL_CLOCK = ("real_time_factor",)


def warm(seconds: float) -> float:
    """A task that imports what an episode task imports, then holds its worker a while."""
    import hybrid_ctrl.experiments.evaluate  # noqa: F401 (the import is the point: it is what a worker pays)

    time.sleep(seconds)
    return seconds


def timed(function, *args, **kwargs):
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


def trial_rows(report: dict) -> list:
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in report["results"]]


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objects", default="sponge,purse", help="comma-separated object names")
    parser.add_argument("--trials", type=integer(1), default=4, help="trials per object")
    parser.add_argument("--duration", type=number(0.0), default=2.0, help="s per episode")
    parser.add_argument("--seed", type=integer(0), default=0)
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    scenario = load_scenario(scenario_path("scripted"))  # the scripted controller
    scenario.duration = args.duration
    objects = args.objects.split(",")
    episodes = len(objects) * args.trials
    load_before = [round(v, 2) for v in os.getloadavg()]

    _, pool_start = timed(parallel_map, warm, [0.0, 0.0], Backend("local", workers=2))
    runs, reference = [], None

    def run(kind: str, workers: int) -> None:
        nonlocal reference
        report, wall = timed(evaluate, scenario, objects, args.trials, args.seed, progress=False,
                             backend=Backend(kind, workers=workers))
        rows = trial_rows(report)
        reference = reference or rows
        start = pool_start if (kind, workers) == ("local", 2) else 0.0
        runs.append({"backend": kind, "workers": workers, "episodes": episodes, "wall_s": round(wall, 2),
                     "episodes_per_s": round(episodes / wall, 3),
                     "episodes_per_s_running": round(episodes / max(wall - start, 1e-9), 3),
                     "results_equal_to_first": rows == reference})

    for workers in (1, 2):
        run("local", workers)
    ray, ray_start = timed(start_local_ray, 2)
    _, ray_warmup = timed(parallel_map, warm, [1.0, 1.0], Backend("ray", workers=2))
    for workers in (1, 2):
        run("ray", workers)
    ray.shutdown()

    rate = {(r["backend"], r["workers"]): r["episodes_per_s_running"] for r in runs}
    out = {"benchmark": "scale", "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
           "load_average_before": load_before, "load_average_after": [round(v, 2) for v in os.getloadavg()],
           "objects": objects, "trials": args.trials, "duration_s": args.duration, "episodes": episodes,
           "pool_start_s": round(pool_start, 2), "ray_start_s": round(ray_start, 2),
           "ray_warmup_s": round(ray_warmup - 1.0, 2), "runs": runs,
           "ray_over_local_at_2": round(rate["ray", 2] / rate["local", 2], 3),
           "local_2_over_1": round(rate["local", 2] / rate["local", 1], 3),
           "ray_2_over_1": round(rate["ray", 2] / rate["ray", 1], 3),
           "goals": {"ray_over_local_at_2": ">= 0.9", "2_over_1": ">= 1.7"}}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
