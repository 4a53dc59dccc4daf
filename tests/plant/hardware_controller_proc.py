"""The controller side as its own process (used by test_hardware_netns.py).

    python hardware_controller_proc.py LCM_URL DURATION

Runs the hardware station + the ramp of hardware_rig.py in real time and prints one JSON line.
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402


def main(url: str, duration: float) -> None:
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from hardware_rig import ramp_source
    from plant.hardware_station import (HardwareConfig, build_hardware_station, make_realtime_simulator,
                                        wait_for_status)


    from pydrake.lcm import DrakeLcm

    config = HardwareConfig(lcm_url=url)
    lcm = DrakeLcm(url)
    seen = wait_for_status(lcm, config.status_channel, 30.0)  # the emulator is up
    station = build_hardware_station(config, lcm=lcm)
    builder = DiagramBuilder()
    hw = builder.AddSystem(station.diagram)
    source = builder.AddSystem(ramp_source())
    builder.Connect(source.get_output_port(), hw.GetInputPort("hand.position_command"))
    fault_log = LogVectorOutput(hw.GetOutputPort("hardware.fault"), builder, 0.003)
    diagram = builder.Build()
    simulator = make_realtime_simulator(diagram, config.realtime_rate)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    log = fault_log.FindLog(context)
    t, fault = log.sample_times(), log.data().T
    sub = hw.GetMyContextFromRoot(context)
    tactile = hw.GetOutputPort("hand.tactile").Eval(sub)
    print(json.dumps({
        "emulator_seen_before_start": bool(seen),
        "q": hw.GetOutputPort("hand.state").Eval(sub)[:16].tolist(),
        "commanded": hw.GetOutputPort("hand.position_commanded").Eval(sub).tolist(),
        "tactile_size": int(tactile.size),
        "tactile_normal_sum": float(tactile[2::3].sum()),
        "fresh_fraction_last_second": float(np.mean(fault[t > duration - 1.0, 0] == 0)),
        "ever_fresh": bool(np.any(fault[:, 0] == 0)),
        "published": station.systems["publisher"].num_published,
        "jitter": station.jitter.stats(),
    }), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
