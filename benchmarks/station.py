"""Real-time factor of the sim station during the scripted grasp, with and without the skin.

    python benchmarks/station.py [--duration S] [--repeats 5] [--object potato_chip_cylinder]

Prints JSON: for each contact model, ``rtf_with_skin`` and ``rtf_without_skin`` (simulated
seconds per wall-clock second, best of the repeats) and the skin's cost three ways:

- ``skin_overhead``: best wall time with the skin over best without, minus 1;
- ``skin_overhead_paired_median``: the median over the repeats of (with / without - 1), each
  pair run back to back so both see the same machine load (robust to load drifting);
- ``skin_update_share``: the time spent inside the skin's own update (reading the contact
  results and spreading them over the taxels, timed around ``TactileSkin._update``) over the
  wall time without the skin: the skin's cost with the machine's noise taken out.

The goal (skin adds at most 25 % to the step time) is checked on the paired median.
"""

import argparse
import copy
import json
import os
import platform
import statistics
import time

import plant.tactile_skin as tactile_skin
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import load_scenario
from sims import scenario_path

# contact model -> the time step its shipped scenario uses (sims/default.yaml, sims/point_contact.yaml)
MODELS = {"hydroelastic_with_fallback": 0.005, "point": 0.002}


class SkinTimer:
    """Accumulates the wall time of every TactileSkin update while installed."""

    def __init__(self):
        self.seconds, self.updates = 0.0, 0
        self._inner = tactile_skin.TactileSkin._update

    def __enter__(self):
        inner, timer = self._inner, self

        def timed(skin, context, discrete_state):
            start = time.perf_counter()
            inner(skin, context, discrete_state)
            timer.seconds += time.perf_counter() - start
            timer.updates += 1

        tactile_skin.TactileSkin._update = timed
        return self

    def __exit__(self, *exc):
        tactile_skin.TactileSkin._update = self._inner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to simulate (default: the scenario's whole episode: approach, pinch, lift, hold)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--object", default="potato_chip_cylinder")
    parser.add_argument("--time-step", type=float, default=None, help="one time step for both models")
    args = parser.parse_args()
    base = load_scenario(scenario_path("scripted"))  # the demonstrator alone: the station's cost
    base.recording = False
    base.duration = args.duration or base.duration
    base.station.object = args.object
    base.randomization.enabled = False
    out = {"object": args.object, "duration": base.duration, "repeats": args.repeats,
           "skin_rate": base.station.skin.rate, "default_contact_model": base.station.contact_model,
           "skin_face_detail_area": base.station.skin.face_detail_area,
           "cpu_count": os.cpu_count(), "machine": platform.machine(),
           "load_average_start": [round(v, 2) for v in os.getloadavg()], "goal_skin_overhead": 0.25}
    for model, time_step in MODELS.items():
        walls = {True: [], False: []}
        skin_seconds, lift = [], None
        for _ in range(args.repeats):
            for with_skin in (True, False):
                scenario = copy.deepcopy(base)
                scenario.station.contact_model = model
                scenario.station.time_step = args.time_step or time_step
                scenario.station.with_skin = with_skin
                with SkinTimer() as timer:
                    summary = run_episode(scenario)
                walls[with_skin].append(summary["wall_time"])
                if with_skin:
                    lift = summary["lift"]
                    skin_seconds.append(timer.seconds)
        with_skin, without = min(walls[True]), min(walls[False])
        paired = [a / b - 1.0 for a, b in zip(walls[True], walls[False])]
        share = [s / b for s, b in zip(skin_seconds, walls[False])]
        out[model] = {"time_step": args.time_step or time_step, "rtf_with_skin": base.duration / with_skin,
                      "rtf_without_skin": base.duration / without,
                      "skin_overhead": with_skin / without - 1.0,
                      "skin_overhead_paired_median": statistics.median(paired),
                      "skin_overhead_paired": [round(p, 3) for p in paired],
                      "skin_update_share": statistics.median(share),
                      "skin_update_ms": 1e3 * statistics.median(skin_seconds) / (base.duration * base.station.skin.rate),
                      "lift_m": lift}
    default = out[base.station.contact_model]
    out["goals_met"] = {"rtf_with_skin_at_least_1.5": default["rtf_with_skin"] >= 1.5,
                        "skin_overhead_at_most_0.25": default["skin_overhead_paired_median"] <= 0.25}
    out["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
