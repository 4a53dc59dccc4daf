"""Contact memory (step 3c of safety_qp.filter): a finger the skin stops reading may open
freely but press again only into what the limits leave, until the memory expires."""
import numpy as np
import pytest

from safety_qp.filter import MEMORY_WIDTH, SafetyCore, empty_memory

from conftest import press, taxels_on

LIGHT_SOFT = np.array([1.0, 0, 0, 1, 1, 0])  # finger limit 2 N, total 4 N


@pytest.fixture(scope="module")
def core(layout, plain_limits, kinematics):
    return SafetyCore(layout, plain_limits, kinematics=kinematics, contact_memory=0.5)  # 50 ticks


def _touch_then_release(core, layout):
    """Tick 1: the index tip presses 1.2 N at rest; returns (state, last, memory after it)."""
    q = np.zeros(16)
    q[1:4] = (0.6, 0.5, 0.4)
    state = np.concatenate([q, np.zeros(16)])
    tactile = press(layout, {k: 0.24 for k in taxels_on(layout, "link_3_tip", 5)})
    tick = core.step(q, state, tactile, LIGHT_SOFT, q, empty_memory())
    assert tick.memory.shape == (4, MEMORY_WIDTH)
    assert tick.memory[0, 0] == 0.0 and np.isinf(tick.memory[1:, 0]).all()  # only the index remembered
    return state, tick.command, tick.memory


def test_a_released_finger_presses_again_only_into_what_the_limits_leave(core, layout):
    state, last, memory = _touch_then_release(core, layout)
    g, force, base = memory[0, 2:6], memory[0, 1], memory[0, 6:10]
    assert np.abs(g).sum() > 0 and force > 1.0
    closing = last.copy()
    closing[0:4] += 0.3 * np.sign(g)  # the policy asks the index to close hard
    blank = np.zeros(3 * layout.num_taxels)  # the skin reads nothing now
    cmd_mem, cmd_free, clamped = last, last, False
    for _ in range(30):  # 30 ticks of asking: the rate limit alone would allow 0.6 rad
        remembered = core.step(closing, state, blank, LIGHT_SOFT, cmd_mem, memory)
        assert remembered.remembered == 1 and not remembered.fallback
        memory, cmd_mem = remembered.memory, remembered.command
        clamped = clamped or remembered.clamped
        predicted = force + g @ (cmd_mem[0:4] - base)
        assert predicted <= 2.0 + 1e-9  # the finger limit, from the remembered linearisation
        cmd_free = core.step(closing, state, blank, LIGHT_SOFT, cmd_free, None).command
    assert clamped
    assert force + g @ (cmd_free[0:4] - base) > 4.0  # without memory it would press on
    np.testing.assert_allclose(cmd_mem[4:], cmd_free[4:])  # other fingers untouched
    assert memory[0, 0] == pytest.approx(30 * core.control_period)


def test_opening_is_free_and_the_memory_expires(core, layout):
    state, last, memory = _touch_then_release(core, layout)
    g = memory[0, 2:6]
    blank = np.zeros(3 * layout.num_taxels)
    opening = last.copy()
    opening[0:4] -= 0.3 * np.sign(g)
    a = core.step(opening, state, blank, LIGHT_SOFT, last, memory)
    b = core.step(opening, state, blank, LIGHT_SOFT, last, None)
    np.testing.assert_allclose(a.command, b.command)
    closing = last.copy()
    closing[0:4] += 0.3 * np.sign(g)
    ticks = int(round(core.contact_memory / core.control_period))
    for _ in range(ticks):  # held at the last command for the memory's whole span: still restrained
        tick = core.step(closing, state, blank, LIGHT_SOFT, last, memory)
        memory = tick.memory
        assert tick.remembered == 1
    expired = core.step(closing, state, blank, LIGHT_SOFT, last, memory)
    assert expired.remembered == 0 and np.isinf(expired.memory[0, 0])
    np.testing.assert_allclose(expired.command, core.step(closing, state, blank, LIGHT_SOFT, last, None).command)


def test_a_nan_tick_keeps_the_memory(core, layout):
    state, last, memory = _touch_then_release(core, layout)
    bad = np.full(3 * layout.num_taxels, np.nan)
    tick = core.step(last, state, bad, LIGHT_SOFT, last, memory)
    assert tick.fallback
    np.testing.assert_array_equal(tick.memory, memory)


def test_a_limits_row_sets_its_own_memory(layout, limits, plain_limits, kinematics):
    """The shipped soft rows remember a finger for 0.2 s whatever the filter's contact_memory."""
    row = limits.for_labels(LIGHT_SOFT)
    assert row.contact_memory == pytest.approx(0.2)
    by_row = SafetyCore(layout, limits, kinematics=kinematics, contact_memory=0.0)
    state, last, memory = _touch_then_release(by_row, layout)
    g = memory[0, 2:6]
    closing = last.copy()
    closing[0:4] += 0.3 * np.sign(g)
    blank = np.zeros(3 * layout.num_taxels)
    for _ in range(int(round(row.contact_memory / by_row.control_period))):
        tick = by_row.step(closing, state, blank, LIGHT_SOFT, last, memory)
        memory = tick.memory
        assert tick.remembered == 1
    assert by_row.step(closing, state, blank, LIGHT_SOFT, last, memory).remembered == 0  # expired after 0.2 s
    off = SafetyCore(layout, plain_limits, kinematics=kinematics, contact_memory=0.0)
    assert off.step(closing, state, blank, LIGHT_SOFT, last, empty_memory()).memory is None  # no row rule: off


def test_negative_memory_is_rejected(layout, limits, kinematics):
    with pytest.raises(ValueError, match="contact_memory"):
        SafetyCore(layout, limits, kinematics=kinematics, contact_memory=-1.0)


def test_the_filter_keeps_its_memory_in_the_context(layout, plain_limits, kinematics):
    from pydrake.systems.analysis import Simulator

    from safety_qp.system import SafetyFilter

    f = SafetyFilter(layout, plain_limits, kinematics=kinematics, contact_memory=0.5)
    context = f.CreateDefaultContext()
    q = np.zeros(16)
    q[1:4] = (0.6, 0.5, 0.4)
    f.GetInputPort("proposal").FixValue(context, q)
    f.GetInputPort("hand.state").FixValue(context, np.concatenate([q, np.zeros(16)]))
    tactile = f.GetInputPort("hand.tactile").FixValue(
        context, press(layout, {k: 0.24 for k in taxels_on(layout, "link_3_tip", 5)}))
    f.GetInputPort("labels").FixValue(context, LIGHT_SOFT)
    simulator = Simulator(f, context)
    simulator.AdvanceTo(0.0)  # initialisation and the first tick
    memory = lambda: context.get_discrete_state(2).get_value().reshape(4, MEMORY_WIDTH)  # noqa: E731
    assert memory()[0, 0] == 0.0 and memory()[0, 1] > 1.0
    tactile.GetMutableData().set_value(np.zeros(3 * layout.num_taxels))  # the skin reads nothing now
    simulator.AdvanceTo(0.055)  # the ticks at 0.01 .. 0.05 read nothing
    assert memory()[0, 0] == pytest.approx(0.05)
    assert np.isinf(memory()[1:, 0]).all()
