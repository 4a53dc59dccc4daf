"""The whole loop's speed: real-time factor on one core and per-tick cost of the systems inside it.

For each controller -- ``scripted`` (the clock demonstrator), ``expert`` (the state-feedback
expert, :mod:`hybrid_ctrl.expert`), ``policy`` (the learned prior alone), ``hybrid`` (the
policy behind the safety filter, what the project runs) and ``hybrid-estimated`` (the hybrid
with ``labels: estimated``: the label estimator, :mod:`learned_prior.label_system`, in the
labels source's place; its tick is ``labels``) -- one episode per
object runs in a fresh process pinned to one core, and the benchmark prints JSON with

- ``real_time_factor``: simulated over wall seconds of the whole episode (the diagram as built
  by ``hybrid_ctrl.diagram.build_diagram``: physics, skin, controller, filter, logs);
- ``cpu_real_time_factor``: simulated seconds over the process's CPU seconds between the
  skin's first and last sample (less sensitive than the wall clock to other work sharing the
  core; the two agree on an idle core);
- ``tick_us``: p50 / p99 of the wall time of one periodic update of the policy system, the
  expert (its re-plans included), the safety filter system and the tactile skin, measured inside the running diagram (their
  ``_update`` wrapped with a timer), and of the policy + filter pair per control tick;
  ``tick_cpu_us``: the same for the thread's CPU time (a tick preempted by another process
  shows in the wall time only);
- ``cpu_us_per_tick``: where one 10 ms control period's CPU time goes, as means: the skin, the
  policy, the filter, the sim station's own Python systems (command sanitiser, penetration
  output) and the rest (the physics, Drake's framework, the log sinks).

Run: ``python benchmarks/closed_loop.py [--objects potato_chip_cylinder,sponge] [--duration 8]
[--core 1] [--checkpoint FILE] [--label-estimator FILE]
[--controllers scripted,expert,policy,hybrid,hybrid-estimated]``. Goals: hybrid
>= 3x real time on one core, the policy + filter tick p99 <= 1 ms.
"""

import argparse
import json
import multiprocessing
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

CONTROLLERS = ("scripted", "expert", "policy", "hybrid", "hybrid-estimated")


def _timed(cls, store: dict, key: str):
    inner = cls._update

    def update(self, context, state):
        cpu, start = time.thread_time(), time.perf_counter()
        out = inner(self, context, state)
        wall = time.perf_counter() - start
        store.setdefault(key, []).append((context.get_time(), wall, time.thread_time() - cpu, time.process_time()))
        return out

    cls._update = update


def _accumulated(cls, name: str, store: dict, key: str):
    """Add the thread CPU time of each call of ``cls.name`` (an update or output callback) to
    ``store[key]``."""
    inner = getattr(cls, name)

    def call(self, context, out):
        cpu = time.thread_time()
        result = inner(self, context, out)
        store[key] = store.get(key, 0.0) + time.thread_time() - cpu
        return result

    setattr(cls, name, call)


def _episode(task) -> dict:
    controller, obj, duration, core, checkpoint, estimator = task
    if core is not None:
        os.sched_setaffinity(0, {core})
    from hybrid_ctrl.episode import run_episode  # noqa: PLC0415 (after pinning: the worker's own imports)
    from hybrid_ctrl.scenario import load_scenario, validate  # noqa: PLC0415
    from hybrid_ctrl.expert import StateExpert  # noqa: PLC0415
    from learned_prior.label_system import LabelEstimatorSystem  # noqa: PLC0415
    from learned_prior.policy import PolicySystem  # noqa: PLC0415
    from plant.station import CommandSanitizer, ObjectPenetration  # noqa: PLC0415
    from plant.tactile_skin import TactileSkin  # noqa: PLC0415
    from safety_qp.system import SafetyFilter  # noqa: PLC0415

    times: dict = {}
    station_cpu: dict = {}
    _timed(PolicySystem, times, "policy")
    _timed(StateExpert, times, "expert")
    _timed(LabelEstimatorSystem, times, "labels")
    _timed(SafetyFilter, times, "filter")
    _timed(TactileSkin, times, "skin")
    for cls, names in ((CommandSanitizer, ("_remember", "_desired", "_commanded")), (ObjectPenetration, ("_calc",))):
        for name in names:  # _desired: a sanitiser that computes the PD desired state in Python
            if hasattr(cls, name):
                _accumulated(cls, name, station_cpu, "station_python")
    scenario = load_scenario(check=False)
    scenario.station.object = obj
    scenario.duration = duration
    scenario.recording = scenario.meshcat = False
    scenario.controller = controller if controller in ("scripted", "expert") else "policy"
    scenario.safety.enabled = controller.startswith("hybrid")
    if controller == "hybrid-estimated":
        scenario.labels = "estimated"
        scenario.label_estimator.checkpoint = estimator or ""
    if checkpoint:
        scenario.policy.checkpoint = checkpoint
    scenario.policy.threads = 1
    summary = run_episode(validate(scenario, "closed-loop benchmark"))
    (t0, *_, cpu0), (t1, *_, cpu1) = times["skin"][0], times["skin"][-1]
    ticks = len(times["skin"])
    split = {k: sum(s[2] for s in v) / ticks * 1e6 for k, v in times.items()}
    split["station_python"] = station_cpu.get("station_python", 0.0) / ticks * 1e6
    split["rest"] = (cpu1 - cpu0) / (ticks - 1) * 1e6 - sum(split.values())
    return {"controller": controller, "object": obj, "real_time_factor": summary["real_time_factor"],
            "cpu_real_time_factor": (t1 - t0) / (cpu1 - cpu0), "success": summary["success"],
            "cpu_us_per_tick": split, "samples": {k: v for k, v in times.items()}}


def _percentiles(values) -> dict:
    v = np.asarray(values, float) * 1e6
    return {"p50": round(float(np.percentile(v, 50)), 1), "p99": round(float(np.percentile(v, 99)), 1)}


def _pair(samples: dict, column: int) -> list:
    """Policy + filter time per control tick (matched by the tick's time); ``column`` 1: wall,
    2: CPU."""
    filt = {s[0]: s[column] for s in samples.get("filter", [])}
    return [s[column] + filt.get(s[0], 0.0) for s in samples.get("policy", [])]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objects", default="potato_chip_cylinder,sponge")
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--core", type=int, default=1, help="CPU core each episode is pinned to (-1: none)")
    parser.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the shipped one)")
    parser.add_argument("--label-estimator", default=None, help="label-estimator checkpoint (default: the shipped one)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="a subset of " + ",".join(CONTROLLERS))
    args = parser.parse_args(argv)
    core = None if args.core < 0 else args.core
    controllers = [c for c in CONTROLLERS if c in args.controllers.split(",")]
    tasks = [(c, o, args.duration, core, args.checkpoint, args.label_estimator) for c in controllers
             for o in args.objects.split(",")]
    ctx = multiprocessing.get_context("spawn")
    results = []
    for task in tasks:  # one at a time, each in a fresh process: no two simulations share the core
        with ProcessPoolExecutor(1, mp_context=ctx) as pool:  # a worker that dies raises, not hangs
            results.append(pool.submit(_episode, task).result())
    report = {"machine": platform.machine(), "cpus": os.cpu_count(), "core": core, "duration": args.duration,
              "load_average_start": os.getloadavg()[0], "controllers": {}}
    for controller in controllers:
        runs = [r for r in results if r["controller"] == controller]
        merged: dict = {}
        for r in runs:
            for key, values in r["samples"].items():
                merged.setdefault(key, []).extend(values)
        entry = {"real_time_factor": {r["object"]: round(r["real_time_factor"], 3) for r in runs},
                 "real_time_factor_min": round(min(r["real_time_factor"] for r in runs), 3),
                 "cpu_real_time_factor": {r["object"]: round(r["cpu_real_time_factor"], 3) for r in runs},
                 "success": {r["object"]: r["success"] for r in runs},
                 "cpu_us_per_tick": {k: round(float(np.mean([r["cpu_us_per_tick"][k] for r in runs])), 1)
                                     for k in runs[0]["cpu_us_per_tick"]}}
        for name, column in (("tick_us", 1), ("tick_cpu_us", 2)):
            entry[name] = {k: _percentiles([s[column] for s in v]) for k, v in merged.items()}
            pairs = [x for r in runs for x in _pair(r["samples"], column)]
            if pairs and "filter" in merged:
                entry[name]["policy_plus_filter"] = _percentiles(pairs)
        report["controllers"][controller] = entry
    report["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
