"""Contact at the default 5 ms step takes no energy from nowhere: every catalog object placed on
the desk stays there, and a box released resting on one edge topples flat with at most the
energy its fall releases.

Against a rigid desk the hard boxes (1e7 Pa) were thrown off the desk or diverged to NaN when
toppling, and the light polystyrene case hopped even when placed flat (docs/station.md,
Numerical stability)."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from plant.objects import load_catalog
from plant.station import StationConfig, build_sim_station

BOXES = [name for name, spec in load_catalog().objects.items() if spec.shape == "box"]
TILTS = ((0, 10.0), (0, 20.0), (0, 30.0), (1, 10.0), (1, 30.0))  # (axis: 0 = x, 1 = y; degrees)
GRAVITY = 9.81


def peak_kinetic_over_released(station, axis: int, tilt_deg: float, duration: float = 0.3) -> float:
    """Release the box resting on an edge parallel to body ``axis`` (x or y), tilted by ``tilt_deg``,
    away from the open hand; return its peak kinetic energy over the potential energy released
    by falling flat (1 for a lossless fall, less when the landing dissipates)."""
    plant, body, spec = station.plant, station.object_body, station.object_spec
    half = np.array(spec.dims) / 2
    theta = np.radians(tilt_deg)
    lever = half[1] if axis == 0 else half[0]  # the half extent that rises off the desk
    z0 = lever * np.sin(theta) + half[2] * np.cos(theta)
    rpy = RollPitchYaw(theta, 0, 0) if axis == 0 else RollPitchYaw(0, theta, 0)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, body, RigidTransform(rpy, [0.10, 0.17, z0 + 1e-4]))
    station.diagram.GetInputPort("hand.position_command").FixValue(context, np.zeros(16))
    inertia = body.default_rotational_inertia().CopyToFullMatrix3()
    peak = 0.0
    dt = station.config.time_step
    for k in range(1, int(round(duration / dt)) + 1):
        simulator.AdvanceTo(k * dt)
        x = plant.GetPositionsAndVelocities(plant_context, station.object_model)
        w_B = plant.EvalBodyPoseInWorld(plant_context, body).rotation().inverse() @ x[7:10]
        peak = max(peak, 0.5 * spec.mass * x[10:13] @ x[10:13] + 0.5 * w_B @ inertia @ w_B)
    return peak / (spec.mass * GRAVITY * (z0 - half[2]))


@pytest.mark.parametrize("name", BOXES)
def test_a_box_toppling_onto_the_desk_gains_no_energy(name):
    station = build_sim_station(StationConfig(object=name, with_skin=False))
    assert station.config.time_step == 0.005
    ratios = {tilt: peak_kinetic_over_released(station, *tilt) for tilt in TILTS}
    assert all(np.isfinite(r) and r < 1.2 for r in ratios.values()), ratios


@pytest.mark.parametrize("name", list(load_catalog().objects))
def test_an_object_placed_on_the_desk_stays_there(name):
    """Placed 0.1 mm above the desk, away from the open hand: in 0.3 s it settles (soft ones sink
    a few mm) but never rises above where it was placed nor moves faster than its drop."""
    station = build_sim_station(StationConfig(object=name, with_skin=False))
    plant, spec = station.plant, station.object_spec
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, 0.10, 0.17, 0.0)
    station.diagram.GetInputPort("hand.position_command").FixValue(context, np.zeros(16))
    plant_context = plant.GetMyContextFromRoot(context)
    placed = spec.half_height + 1e-4
    rise, speed = 0.0, 0.0
    for k in range(1, 61):
        simulator.AdvanceTo(k * station.config.time_step)
        x = plant.GetPositionsAndVelocities(plant_context, station.object_model)
        rise, speed = max(rise, x[6] - placed), max(speed, np.linalg.norm(x[10:13]))
    assert rise < 1e-3 and speed < 0.2, (rise, speed)


def test_the_desk_modulus_must_be_positive():
    with pytest.raises(ValueError, match="desk_hydroelastic_modulus"):
        build_sim_station(StationConfig(desk_hydroelastic_modulus=0.0, with_skin=False))
