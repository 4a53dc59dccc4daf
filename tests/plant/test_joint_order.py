"""Driver joint orders: mappings by name, both ways."""

import numpy as np
import pytest

from plant.allegro_figures import JOINT_NAMES
from plant.joint_order import JointOrder, available_joint_orders, joint_order

PROJECT = np.arange(16, dtype=float) * 0.1  # joint_i -> 0.1 * i


@pytest.mark.parametrize("name", ["project", "ros1", "drake_example"])
def test_round_trip(name):
    order = joint_order(name)
    rng = np.random.default_rng(1)
    p = rng.normal(size=16)
    np.testing.assert_array_equal(order.to_project(order.to_driver(p)), p)
    np.testing.assert_array_equal(order.to_driver(order.to_project(p)), p)


def test_drake_example_is_thumb_first():
    order = joint_order("drake_example")
    driver = order.to_driver(PROJECT)
    # slots 0-3: thumb (joint_12..15), then index, middle, ring
    np.testing.assert_allclose(driver, 0.1 * np.array([12, 13, 14, 15, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]))
    assert order.mapping()["joint_12"] == 0 and order.mapping()["joint_0"] == 4
    # a driver vector with slot i = i maps joint_12 -> 0 and joint_0 -> 4
    back = order.to_project(np.arange(16, dtype=float))
    assert back[12] == 0 and back[0] == 4 and back[11] == 15


def test_ros1_is_index_first_thumb_last_with_its_own_names():
    order = joint_order("ros1")
    np.testing.assert_array_equal(order.to_driver(PROJECT), PROJECT)
    assert order.names[-4:] == JOINT_NAMES[12:]
    assert order.driver_names[0] == "joint_0.0" and order.driver_names[15] == "joint_15.0"


def test_unknown_and_invalid_orders_are_errors():
    with pytest.raises(KeyError, match="drake_example"):
        joint_order("wonik")
    with pytest.raises(ValueError):
        JointOrder("broken", JOINT_NAMES[:15] + ("joint_0",))
    with pytest.raises(ValueError):
        joint_order("project").to_driver(np.zeros(15))
    assert {"project", "ros1", "drake_example"} <= set(available_joint_orders())
