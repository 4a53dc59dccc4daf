"""The skin-frame LCM type: LCM's fingerprint rule, byte-exact encoding, Drake's LCM systems."""

import importlib
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest
from drake import lcmt_allegro_command, lcmt_allegro_status

from plant.lcm_tactile import (LCM_DEFINITION, SKIN_FRAME_MEMBERS, lcmt_skin_frame,
                               make_skin_frame, packed_fingerprint, struct_hash, tolerant)

STATUS_MEMBERS = [("utime", "int64_t", ()), ("num_joints", "int32_t", ())] + [
    (name, "double", ("num_joints",)) for name in (
        "joint_position_measured", "joint_velocity_estimated", "joint_position_commanded",
        "joint_torque_commanded")]
COMMAND_MEMBERS = [("utime", "int64_t", ()), ("num_joints", "int32_t", ()),
                   ("joint_position", "double", ("num_joints",)), ("num_torques", "int32_t", ()),
                   ("joint_torque", "double", ("num_torques",))]


def known_frame():
    values = np.arange(12, dtype=float) * 0.25 - 1.0  # exact in float32
    return make_skin_frame(1_234_567, "tiny-4", "abcdef0123456789", values)


def test_fingerprint_rule_reproduces_drakes_generated_types():
    assert packed_fingerprint(struct_hash(STATUS_MEMBERS)) == lcmt_allegro_status._get_packed_fingerprint()
    assert packed_fingerprint(struct_hash(COMMAND_MEMBERS)) == lcmt_allegro_command._get_packed_fingerprint()


def test_fingerprint_of_skin_frame_is_the_lcm_gen_value():
    # 0x647917fb37dd9f91 is what lcm-gen 1.5.3 writes for LCM_DEFINITION.
    assert struct_hash(SKIN_FRAME_MEMBERS) == 0x647917FB37DD9F91
    assert lcmt_skin_frame._get_packed_fingerprint() == packed_fingerprint(0x647917FB37DD9F91)


def test_known_message_bytes_by_hand():
    data = known_frame().encode()
    expected = (packed_fingerprint(0x647917FB37DD9F91) + struct.pack(">q", 1_234_567)
                + struct.pack(">I", 7) + b"tiny-4\0" + struct.pack(">I", 17) + b"abcdef0123456789\0"
                + struct.pack(">i", 4) + struct.pack(">12f", *(np.arange(12) * 0.25 - 1.0)))
    assert data == expected
    back = lcmt_skin_frame.decode(data)
    assert (back.utime, back.layout_name, back.layout_fingerprint, back.num_taxels) == (
        1_234_567, "tiny-4", "abcdef0123456789", 4)
    np.testing.assert_array_equal(back.values(), np.arange(12) * 0.25 - 1.0)
    assert back.encode() == data


def test_decode_rejects_other_types_and_tolerant_decode_does_not_raise():
    other = lcmt_allegro_status()
    other.num_joints = 0
    with pytest.raises(ValueError):
        lcmt_skin_frame.decode(other.encode())
    Tolerant = tolerant(lcmt_skin_frame)
    bad = Tolerant.decode(other.encode())
    assert bad.decode_error and bad.num_taxels == 0
    truncated = Tolerant.decode(known_frame().encode()[:-5])
    assert truncated.decode_error
    good = Tolerant.decode(known_frame().encode())
    assert good.decode_error is None and good.num_taxels == 4


@pytest.fixture(scope="module")
def lcm_gen_module(tmp_path_factory):
    exe = shutil.which("lcm-gen")
    if exe is None:
        pytest.skip("lcm-gen not on PATH (pip install lcm ships it)")
    out = tmp_path_factory.mktemp("lcmgen")
    (out / "skin.lcm").write_text(LCM_DEFINITION)
    subprocess.run([exe, "--python", "--ppath", str(out), str(out / "skin.lcm")], check=True,
                   capture_output=True)
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module("hybrid_ctrl_lcm.lcmt_skin_frame").lcmt_skin_frame
    finally:
        sys.path.remove(str(out))
        for name in [m for m in sys.modules if m.startswith("hybrid_ctrl_lcm")]:
            del sys.modules[name]


def test_byte_exact_against_lcm_gen_output(lcm_gen_module):
    Ref = lcm_gen_module
    assert Ref._get_packed_fingerprint() == lcmt_skin_frame._get_packed_fingerprint()
    rng = np.random.default_rng(0)
    ours = make_skin_frame(987_654_321_012, "paper-384", "685ba5abd48e0c01",
                           rng.normal(size=384 * 3).astype(np.float32))
    ref = Ref()
    ref.utime, ref.layout_name, ref.layout_fingerprint = ours.utime, ours.layout_name, ours.layout_fingerprint
    ref.num_taxels = ours.num_taxels
    ref.force = [tuple(float(x) for x in row) for row in np.asarray(ours.force, np.float32)]
    assert ref.encode() == ours.encode()
    decoded = Ref.decode(ours.encode())
    np.testing.assert_array_equal(np.array(decoded.force, np.float32), np.asarray(ours.force, np.float32))
    assert lcmt_skin_frame.decode(ref.encode()).encode() == ref.encode()


def test_python_lcm_package_delivers_the_frame():
    lcm = pytest.importorskip("lcm")
    bus = lcm.LCM("memq://")
    got = []
    bus.subscribe("SKIN", lambda channel, data: got.append(lcmt_skin_frame.decode(data)))
    bus.publish("SKIN", known_frame().encode())
    bus.handle_timeout(100)
    assert len(got) == 1 and got[0].layout_fingerprint == "abcdef0123456789"


def test_drake_subscriber_and_publisher_systems_accept_the_type():
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
    from pydrake.systems.primitives import ConstantValueSource
    from pydrake.common.value import AbstractValue

    bus = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(bus))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(known_frame())))
    pub = builder.AddSystem(LcmPublisherSystem.Make("SKIN", lcmt_skin_frame, bus, publish_period=0.01))
    sub = builder.AddSystem(LcmSubscriberSystem.Make("SKIN", lcmt_skin_frame, bus))
    builder.Connect(source.get_output_port(), pub.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.05)
    msg = sub.get_output_port().Eval(sub.GetMyContextFromRoot(simulator.get_context()))
    assert msg.layout_name == "tiny-4" and msg.num_taxels == 4
    np.testing.assert_array_equal(msg.values(), known_frame().values())
