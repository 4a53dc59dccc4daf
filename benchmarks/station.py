"""Real-time factor of the sim station during the scripted grasp, with and without the skin.

    python benchmarks/station.py [--duration S] [--repeats 2] [--object potato_chip_cylinder]

Prints JSON: for each contact model, ``rtf_with_skin``, ``rtf_without_skin`` (simulated
seconds per wall-clock second, best of the repeats) and ``skin_overhead`` (the fraction the
skin adds to the step time). Runs with and without the skin alternate, so both see the
same machine load.
"""

import argparse
import copy
import json
import os
import platform

from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import load_scenario

# contact model -> the time step its shipped scenario uses (sims/default.yaml, sims/point_contact.yaml)
MODELS = {"hydroelastic_with_fallback": 0.005, "point": 0.002}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to simulate (default: the scenario's whole episode: approach, pinch, lift, hold)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--object", default="potato_chip_cylinder")
    parser.add_argument("--time-step", type=float, default=None, help="one time step for both models")
    args = parser.parse_args()
    base = load_scenario()
    base.recording = False
    base.duration = args.duration or base.duration
    base.station.object = args.object
    base.randomization.enabled = False
    out = {"object": args.object, "duration": base.duration,
           "skin_rate": base.station.skin.rate, "default_contact_model": base.station.contact_model,
           "cpu_count": os.cpu_count(), "machine": platform.machine()}
    for model, time_step in MODELS.items():
        walls = {True: [], False: []}
        lift = None
        for _ in range(args.repeats):
            for with_skin in (True, False):
                scenario = copy.deepcopy(base)
                scenario.station.contact_model = model
                scenario.station.time_step = args.time_step or time_step
                scenario.station.with_skin = with_skin
                summary = run_episode(scenario)
                walls[with_skin].append(summary["wall_time"])
                if with_skin:
                    lift = summary["lift"]
        with_skin, without = min(walls[True]), min(walls[False])
        out[model] = {"time_step": args.time_step or time_step, "rtf_with_skin": base.duration / with_skin,
                      "rtf_without_skin": base.duration / without,
                      "skin_overhead": with_skin / without - 1.0, "lift_m": lift}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
