"""The pull on the object (plant/object_pull.py): its force, window and point, in the station."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from plant.object_pull import ObjectPull, ObjectPullConfig
from plant.station import StationConfig, add_sim_station, build_sim_station

G = 9.81
STEP = 0.005  # the station's time step
AWAY = (0.33, 0.2)  # (x, y) on the desk, clear of the open hand (fingertips at x < 0.25, |y| < 0.08)


def _station_with_pull(force_W, onset, duration, obj="saran_wrap"):
    """The sim station (``obj``, no skin) plus an ObjectPull of ``force_W`` on its object; the
    hand held open at its start."""
    builder = DiagramBuilder()
    station = add_sim_station(builder, StationConfig(object=obj, with_skin=False))
    pull = builder.AddSystem(ObjectPull(station.object_body, force_W, onset, duration))
    builder.Connect(pull.get_output_port(), station.plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station.systems["sanitizer"].GetInputPort("position_command").FixValue(
        station.systems["sanitizer"].GetMyContextFromRoot(context), np.zeros(16))
    return station, pull, simulator


def _object_state(station, simulator):
    plant = station.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    X = plant.EvalBodyPoseInWorld(context, station.object_body)
    V = plant.EvalBodySpatialVelocityInWorld(context, station.object_body)
    return X.translation().copy(), V.translational().copy(), V.rotational().copy()


def test_an_upward_pull_larger_than_the_weight_lifts_a_resting_object_at_f_minus_mg_over_m():
    # saran_wrap: a hard box (45 x 150 x 45 mm), 0.1 kg: F - m g = 1.02 N up
    force, onset, duration = 2.0, 0.3, 0.15
    station, _, simulator = _station_with_pull([0.0, 0.0, force], onset, duration)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, *AWAY, 0.0)
    mass = station.object_spec.mass
    simulator.AdvanceTo(onset)
    rest, v_rest, _ = _object_state(station, simulator)
    assert abs(v_rest[2]) < 1e-3  # resting on the desk before the pull
    # Once it has left the desk (within the first step: it rests 50 um deep in the compliant
    # desk) nothing but gravity and the pull act on it, and a free body in the discrete plant
    # moves by exactly v+ = v + h (F/m - g). The window starts 20 ms after the onset, when it is
    # millimetres clear of the desk, so the tolerance (1e-6 relative) is the solver's
    # convergence; a force that missed a step of the window would be off by 10 %, one 1 %
    # smaller or larger by 2 % of F - m g.
    t1, t2 = onset + 0.02, onset + 0.12
    simulator.AdvanceTo(t1)
    p1, v1, w1 = _object_state(station, simulator)
    assert p1[2] - rest[2] > 1e-3  # off the desk
    simulator.AdvanceTo(t2)
    p2, v2, w2 = _object_state(station, simulator)
    expected = (force - mass * G) / mass
    measured = (v2 - v1) / (t2 - t1)
    assert measured[2] == pytest.approx(expected, rel=1e-6)
    np.testing.assert_allclose(measured[:2], 0.0, atol=1e-6)
    # and it rises as the plant's symplectic Euler step integrates that acceleration
    # (z+ = z + h v+: over T = N h, T v1 + a T (T + h) / 2)
    T = t2 - t1
    assert p2[2] - p1[2] == pytest.approx(v1[2] * T + expected * T * (T + STEP) / 2, rel=1e-6)
    # applied at the centre of mass: a symmetric object pulled straight up does not start to
    # spin (1 cm off the centre, 2 N would turn it at ~100 rad/s^2)
    assert np.linalg.norm(w2 - w1) < 1e-6 and np.linalg.norm(w2) < 1e-2


def test_the_port_applies_the_force_at_the_centre_of_mass_only_inside_the_window():
    station, pull, simulator = _station_with_pull([0.0, 1.5, 0.0], onset=0.1, duration=0.3)
    context = pull.CreateDefaultContext()
    for t, on in ((0.0, False), (0.0999, False), (0.1, True), (0.25, True), (0.3999, True), (0.4, False), (5.0, False)):
        context.SetTime(t)
        forces = pull.get_output_port().Eval(context)
        assert len(forces) == (1 if on else 0), t
        if on:
            f = forces[0]
            assert f.body_index == station.object_body.index()
            np.testing.assert_array_equal(f.p_BoBq_B, station.object_body.default_com())
            np.testing.assert_array_equal(f.F_Bq_W.rotational(), np.zeros(3))  # no torque about the CoM
            np.testing.assert_array_equal(f.F_Bq_W.translational(), [0.0, 1.5, 0.0])
    with pytest.raises(ValueError, match="positive duration"):
        ObjectPull(station.object_body, [0, 0, 1], 0.0, 0.0)


@pytest.mark.parametrize("direction, axis", [("down", [0.0, 0.0, -1.0]), ("sideways", [0.0, 1.0, 0.0])])
def test_the_stations_pull_accelerates_a_falling_object_by_f_over_m_only_in_its_window(direction, axis):
    # Dropped from above the hand's height, away from it: free fall, so the body's acceleration
    # is g exactly outside the window and g + F/m inside it (the same exact discrete update).
    force, onset, duration = 1.0, 0.04, 0.05
    pull = ObjectPullConfig(enabled=True, direction=direction, magnitude=force, onset=onset, duration=duration)
    station = build_sim_station(StationConfig(object="mayonnaise", with_skin=False, pull=pull))
    assert isinstance(station.systems["pull"], ObjectPull)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.diagram.GetInputPort("hand.position_command").FixValue(context, np.zeros(16))
    station.set_object_pose(context, *AWAY, 0.0, z=0.25)
    mass = station.object_spec.mass
    gravity = np.array([0.0, 0.0, -G])
    pulled = gravity + force / mass * np.array(axis)  # the documented axes: -z world, +y world
    times = (0.01, onset, onset + duration, onset + duration + 0.04)
    velocity = []
    for t in times:
        simulator.AdvanceTo(t)
        velocity.append(_object_state(station, simulator)[1])
    before, during, after = np.diff(velocity, axis=0) / np.diff(times)[:, None]
    np.testing.assert_allclose(before, gravity, atol=1e-6)
    np.testing.assert_allclose(during, pulled, atol=1e-6)
    np.testing.assert_allclose(after, gravity, atol=1e-6)
    assert np.linalg.norm(_object_state(station, simulator)[2]) < 1e-9  # at the CoM: no spin


def test_a_disabled_pull_adds_nothing():
    station = build_sim_station(StationConfig(object="sponge", with_skin=False))
    assert "pull" not in station.systems
