"""Speed of demonstration collection with 1 and 2 workers, printed as JSON.

    python benchmarks/collect.py [--objects plastic_tube,sponge] [--trials 6] [--duration 17]

Runs ``hybrid_ctrl.collect.collect`` (the real pipeline: spawned workers simulate, the parent
writes the HDF5 shards and merges them) into a temporary folder, once with each worker count,
and reports ``sim_seconds_per_wall_second`` (episodes x episode duration over the wall time of
the whole call: worker start-up, simulation and writing included) and ``speedup_2_over_1``
(goal: at least 1.7). Failed attempts count as simulated time too (they were simulated).
"""

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from hybrid_ctrl.demos.collect import CollectConfig, collect


def run(workers: int, args, folder: Path) -> dict:
    out = folder / f"demos-{workers}.h5"
    cfg = CollectConfig(out=out, objects=args.objects, trials=args.trials, workers=workers,
                        duration=args.duration, seed=args.seed, progress=False)
    start = time.perf_counter()
    result = collect(cfg)
    wall = time.perf_counter() - start
    simulated = result.episodes * args.duration
    return {"workers": workers, "episodes": result.episodes, "trials_kept": len(result.collected),
            "wall_s": round(wall, 2), "sim_seconds_per_wall_second": round(simulated / wall, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objects", default="plastic_tube,sponge")
    parser.add_argument("--trials", type=int, default=6, help="trial slots per object")
    parser.add_argument("--duration", type=float, default=17.0, help="s per episode (the collection default)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="collect-bench-") as tmp:
        one = run(1, args, Path(tmp))
        two = run(2, args, Path(tmp))
    out = {"benchmark": "collect", "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
           "load_average_after": [round(v, 2) for v in os.getloadavg()],
           "objects": args.objects, "trials": args.trials, "duration": args.duration,
           "one_worker": one, "two_workers": two,
           "speedup_2_over_1": round(two["sim_seconds_per_wall_second"] / one["sim_seconds_per_wall_second"], 3),
           "goal_speedup": 1.7}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
