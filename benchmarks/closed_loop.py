"""The whole loop's speed: real-time factor on one core and per-tick cost of the systems inside it.

For each controller -- ``scripted`` (the demonstrator), ``policy`` (the learned prior alone)
and ``hybrid`` (the policy behind the safety filter, what the project runs) -- one episode per
object runs in a fresh process pinned to one core, and the benchmark prints JSON with

- ``real_time_factor``: simulated over wall seconds of the whole episode (the diagram as built
  by ``hybrid_ctrl.diagram.build_diagram``: physics, skin, controller, filter, logs);
- ``tick_us``: p50 / p99 of the wall time of one periodic update of the policy system, the
  safety filter system and the tactile skin, measured inside the running diagram (their
  ``_update`` wrapped with a timer), and of the policy + filter pair per control tick.

Run: ``python benchmarks/closed_loop.py [--objects potato_chip_cylinder,sponge] [--duration 8]
[--core 1] [--checkpoint FILE]``. Goals (issue 17): hybrid >= 3x real time on one core, the
policy + filter tick p99 <= 1 ms.
"""

import argparse
import json
import multiprocessing
import os
import platform
import time

import numpy as np

CONTROLLERS = ("scripted", "policy", "hybrid")


def _timed(cls, store: dict, key: str):
    inner = cls._update

    def update(self, context, state):
        start = time.perf_counter()
        out = inner(self, context, state)
        store.setdefault(key, []).append((context.get_time(), time.perf_counter() - start))
        return out

    cls._update = update


def _episode(task) -> dict:
    controller, obj, duration, core, checkpoint = task
    if core is not None:
        os.sched_setaffinity(0, {core})
    from hybrid_ctrl.episode import run_episode  # noqa: PLC0415 (after pinning: the worker's own imports)
    from hybrid_ctrl.scenario import load_scenario, validate  # noqa: PLC0415
    from learned_prior.policy import PolicySystem  # noqa: PLC0415
    from plant.tactile_skin import TactileSkin  # noqa: PLC0415
    from safety_qp.system import SafetyFilter  # noqa: PLC0415

    times: dict = {}
    _timed(PolicySystem, times, "policy")
    _timed(SafetyFilter, times, "filter")
    _timed(TactileSkin, times, "skin")
    scenario = load_scenario(check=False)
    scenario.station.object = obj
    scenario.duration = duration
    scenario.recording = scenario.meshcat = False
    scenario.controller = "scripted" if controller == "scripted" else "policy"
    scenario.safety.enabled = controller == "hybrid"
    if checkpoint:
        scenario.policy.checkpoint = checkpoint
    scenario.policy.threads = 1
    summary = run_episode(validate(scenario, "closed-loop benchmark"))
    return {"controller": controller, "object": obj, "real_time_factor": summary["real_time_factor"],
            "success": summary["success"], "samples": {k: v for k, v in times.items()}}


def _percentiles(values) -> dict:
    v = np.asarray(values, float) * 1e6
    return {"p50": round(float(np.percentile(v, 50)), 1), "p99": round(float(np.percentile(v, 99)), 1)}


def _pair(samples: dict) -> list:
    """Policy + filter time per control tick (matched by the tick's time)."""
    filt = dict(samples.get("filter", []))
    return [dt + filt.get(t, 0.0) for t, dt in samples.get("policy", [])]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objects", default="potato_chip_cylinder,sponge")
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--core", type=int, default=1, help="CPU core each episode is pinned to (-1: none)")
    parser.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the shipped one)")
    args = parser.parse_args(argv)
    core = None if args.core < 0 else args.core
    tasks = [(c, o, args.duration, core, args.checkpoint) for c in CONTROLLERS for o in args.objects.split(",")]
    ctx = multiprocessing.get_context("spawn")
    results = []
    for task in tasks:  # one at a time, each in a fresh process: no two simulations share the core
        with ctx.Pool(1) as pool:
            results.append(pool.apply(_episode, (task,)))
    report = {"machine": platform.machine(), "cpus": os.cpu_count(), "core": core, "duration": args.duration,
              "load_average_start": os.getloadavg()[0], "controllers": {}}
    for controller in CONTROLLERS:
        runs = [r for r in results if r["controller"] == controller]
        merged: dict = {}
        for r in runs:
            for key, values in r["samples"].items():
                merged.setdefault(key, []).extend(values)
        entry = {"real_time_factor": {r["object"]: round(r["real_time_factor"], 3) for r in runs},
                 "real_time_factor_min": round(min(r["real_time_factor"] for r in runs), 3),
                 "success": {r["object"]: r["success"] for r in runs},
                 "tick_us": {k: _percentiles([dt for _, dt in v]) for k, v in merged.items()}}
        pairs = [x for r in runs for x in _pair(r["samples"])]
        if pairs and "filter" in merged:
            entry["tick_us"]["policy_plus_filter"] = _percentiles(pairs)
        report["controllers"][controller] = entry
    report["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
