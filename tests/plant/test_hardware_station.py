"""The hardware station on its own: config, decoders, kinematics plant, Meshcat, CLI."""

import json

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable

from plant.hardware_station import HardwareConfig, build_hardware_station
from plant.joint_order import joint_order
from plant.lcm_systems import AllegroStatusDecoder, SkinFrameDecoder, TolerantSkinFrame, TolerantStatus
from plant.lcm_tactile import make_skin_frame


def test_config_loads_with_yaml_load_typed_and_validates():
    from pydrake.common.yaml import yaml_load_typed

    cfg = yaml_load_typed(schema=HardwareConfig, data="status_channel: HAND_STATUS\n"
                          "driver_joint_order: ros1\nmax_status_age_periods: 8\nwatch_tactile: false\n")
    assert (cfg.status_channel, cfg.driver_joint_order, cfg.max_status_age_periods, cfg.watch_tactile) == (
        "HAND_STATUS", "ros1", 8.0, False)
    assert cfg.lcm_url == "memq://" and cfg.status_period == 0.003 and cfg.control_period == 0.01
    assert cfg.status_limits().max_age == pytest.approx(0.024)
    with pytest.raises(KeyError, match="known"):
        HardwareConfig(driver_joint_order="nope").validate()
    with pytest.raises(ValueError, match="publish_offset"):
        HardwareConfig(publish_offset=0.02).validate()


def _status(num_joints, order_name="drake_example"):
    q = np.arange(16) * 0.01 + 0.3
    msg = TolerantStatus()
    msg.utime, msg.num_joints = 12_000, num_joints
    d = joint_order(order_name).to_driver(q)[:num_joints]
    msg.joint_position_measured = tuple(d)
    msg.joint_velocity_estimated = tuple(-d)
    msg.joint_position_commanded = tuple(d)
    msg.joint_torque_commanded = tuple(0 * d)
    return q, msg


def test_status_decoder_maps_driver_order_and_rejects_malformed():
    decoder = AllegroStatusDecoder(joint_order("drake_example"), np.zeros(16))
    context = decoder.CreateDefaultContext()
    decoder.get_input_port().FixValue(context, AbstractValue.Make(TolerantStatus()))  # nothing yet
    np.testing.assert_array_equal(decoder.GetOutputPort("stamp").Eval(context), [0, 0, 0])
    q, msg = _status(16)
    decoder.get_input_port().FixValue(context, AbstractValue.Make(msg))
    x = decoder.GetOutputPort("state").Eval(context)
    np.testing.assert_allclose(x[:16], q)
    np.testing.assert_allclose(x[16:], -q)
    np.testing.assert_array_equal(decoder.GetOutputPort("stamp").Eval(context), [1, 0.012, 1])
    _, short = _status(15)
    decoder.get_input_port().FixValue(context, AbstractValue.Make(short))
    np.testing.assert_array_equal(decoder.GetOutputPort("state").Eval(context), np.zeros(32))
    assert decoder.GetOutputPort("stamp").Eval(context)[2] == 0
    junk = TolerantStatus.decode(b"not a status message")
    decoder.get_input_port().FixValue(context, AbstractValue.Make(junk))
    assert list(decoder.GetOutputPort("stamp").Eval(context)[[0, 2]]) == [1, 0]


def test_skin_decoder_checks_fingerprint_and_size():
    decoder = SkinFrameDecoder(4, "aaaa")
    context = decoder.CreateDefaultContext()
    values = np.arange(12, dtype=float)
    for fingerprint, n, ok in (("aaaa", 4, True), ("bbbb", 4, False), ("aaaa", 3, False)):
        frame = TolerantSkinFrame.decode(make_skin_frame(5, "x", fingerprint, values[:3 * n]).encode())
        decoder.get_input_port().FixValue(context, AbstractValue.Make(frame))
        out = decoder.GetOutputPort("tactile").Eval(context)
        assert out.shape == (12,)
        np.testing.assert_array_equal(out, values if ok else np.zeros(12))
        assert decoder.GetOutputPort("stamp").Eval(context)[2] == float(ok)


def test_station_ports_and_kinematics_plant():
    station = build_hardware_station(HardwareConfig(), layout="paper-384")
    d = station.diagram
    assert d.GetInputPort("hand.position_command").size() == 16
    sizes = {n: d.GetOutputPort(n).size() for n in ("hand.state", "hand.tactile", "hand.position_commanded",
                                                     "hardware.fault", "hardware.driver_commanded")}
    assert sizes == {"hand.state": 32, "hand.tactile": 1152, "hand.position_commanded": 16,
                     "hardware.fault": 4, "hardware.driver_commanded": 16}
    context = d.CreateDefaultContext()
    d.GetInputPort("hand.position_command").FixValue(context, np.zeros(16))
    fault = d.GetOutputPort("hardware.fault").Eval(context)
    assert fault[0] == 1  # nothing received: faulted from the start
    plant = station.plant
    pc = plant.CreateDefaultContext()
    frame = plant.GetBodyByName("link_3_tip").body_frame()
    J = plant.CalcJacobianTranslationalVelocity(pc, JacobianWrtVariable.kV, frame, np.zeros(3),
                                                plant.world_frame(), plant.world_frame())
    assert J.shape == (3, 16) and np.abs(J[:, station.indexing.v_index[:4]]).max() > 0.01
    assert np.abs(J[:, station.indexing.v_index[4:]]).max() == 0.0  # only the index finger moves it


def test_station_draws_the_measured_hand_in_meshcat():
    from plant.meshcat_skin import start_meshcat

    meshcat = start_meshcat()
    station = build_hardware_station(HardwareConfig(), meshcat, layout="paper-384")
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(station.diagram)
    station.diagram.GetInputPort("hand.position_command").FixValue(simulator.get_mutable_context(), np.zeros(16))
    simulator.AdvanceTo(0.1)
    assert meshcat.HasPath("/drake/hardware")


def test_emulate_hardware_command_line(tmp_path, capsys):
    from hybrid_ctrl.commands import emulate_hardware

    scenario = tmp_path / "hw.yaml"
    scenario.write_text("hardware: {driver_joint_order: ros1, status_channel: S2}\n"
                        "emulator: {faults: [{kind: drop_status, start: 0.05, stop: 0.1}]}\n")
    assert emulate_hardware.main(["--scenario", str(scenario), "--duration", "0.2", "--json",
                                  "--realtime-rate", "0"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # 0.2 s of 3 ms status, 0.05 s of it dropped; 10 ms skin frames
    assert report["status_published"] == pytest.approx(67 - 17, abs=2)
    assert report["tactile_published"] == pytest.approx(20, abs=1)
    assert report["last_command_utime_s"] is None and len(report["hand_q"]) == 16
    bad = tmp_path / "bad.yaml"
    bad.write_text("hardware: {driver_joint_order: wonik}\n")
    assert emulate_hardware.main(["--scenario", str(bad), "--duration", "0.1"]) == 2
    assert "wonik" in capsys.readouterr().err
