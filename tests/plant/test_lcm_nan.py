"""NaN or inf in any received field is a fault of that stream: the decoders mark the message
invalid (so the watchdog raises STATUS_INVALID / TACTILE_LAYOUT) and never pass the values on."""
import numpy as np
import pytest
from drake import lcmt_allegro_status
from pydrake.common.value import AbstractValue

from plant.joint_order import joint_order
from plant.lcm_systems import AllegroStatusDecoder, SkinFrameDecoder, TolerantSkinFrame, TolerantStatus
from plant.lcm_tactile import make_skin_frame

Q0 = np.full(16, 0.1)


def _status(field=None, value=np.nan):
    msg = lcmt_allegro_status()
    msg.utime, msg.num_joints = 1000, 16
    msg.joint_position_measured = [0.2] * 16
    msg.joint_velocity_estimated = [0.0] * 16
    msg.joint_position_commanded = [0.2] * 16
    msg.joint_torque_commanded = [0.0] * 16
    if field:
        values = list(getattr(msg, field))
        values[5] = value
        setattr(msg, field, values)
    return TolerantStatus.decode(msg.encode())


def _eval(system, msg, port):
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, AbstractValue.Make(msg))
    return system.GetOutputPort(port).Eval(context)


@pytest.mark.parametrize("field", ["joint_position_measured", "joint_velocity_estimated", "joint_position_commanded"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_status_with_a_non_finite_field_is_invalid(field, value):
    decoder = AllegroStatusDecoder(joint_order("project"), Q0)
    assert _eval(decoder, _status(), "stamp")[2] == 1.0
    stamp = _eval(decoder, _status(field, value), "stamp")
    assert stamp[0] == 1.0 and stamp[2] == 0.0  # received, not valid: a fault
    state = _eval(decoder, _status(field, value), "state")
    assert np.isfinite(state).all() and np.array_equal(state[:16], Q0)


@pytest.mark.parametrize("value", [np.nan, -np.inf])
def test_a_skin_frame_with_a_non_finite_force_is_invalid_and_reads_zero(value):
    decoder = SkinFrameDecoder(4, "abcd")
    good = np.linspace(0, 1, 12)
    frame = TolerantSkinFrame.decode(make_skin_frame(1000, "tiny", "abcd", good).encode())
    assert _eval(decoder, frame, "stamp")[2] == 1.0
    bad = good.copy()
    bad[7] = value
    frame = TolerantSkinFrame.decode(make_skin_frame(1000, "tiny", "abcd", bad).encode())
    assert _eval(decoder, frame, "stamp")[2] == 0.0
    assert np.array_equal(_eval(decoder, frame, "tactile"), np.zeros(12))
