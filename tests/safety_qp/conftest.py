"""Shared fixtures for the safety_qp tests: the paper's layout, the limits table, kinematics."""

import numpy as np
import pytest

from plant.allegro_figures import REVOLUTE_JOINTS


@pytest.fixture(scope="session")
def layout():
    from plant.skin_layout import load_layout

    return load_layout("paper-384")


@pytest.fixture(scope="session")
def limits():
    from safety_qp.limits import load_limits

    return load_limits()


@pytest.fixture(scope="session")
def plain_limits(limits):
    """The shipped table with every row's own approach rules (free_finger_speed,
    free_finger_ramp, contact_memory) cleared: the filter's arguments then apply to every row."""
    import dataclasses

    from safety_qp.limits import LimitsTable

    rows = {key: dataclasses.replace(row, free_finger_speed=None, free_finger_ramp=None, contact_memory=None)
            for key, row in limits.classes.items()}
    return LimitsTable(classes=rows, taxel_max=limits.taxel_max, objects=limits.objects, source=limits.source)


@pytest.fixture(scope="session")
def kinematics():
    from safety_qp.kinematics import HandKinematics

    return HandKinematics()


@pytest.fixture(scope="session")
def joint_limits():
    lower = np.array([j.lower for j in REVOLUTE_JOINTS])
    upper = np.array([j.upper for j in REVOLUTE_JOINTS])
    return lower, upper


def press(layout, taxel_forces):
    """A tactile vector (3N) with the given {taxel index: normal force} and no shear."""
    tactile = np.zeros(3 * layout.num_taxels)
    for k, f in taxel_forces.items():
        tactile[3 * k + 2] = f
    return tactile


def taxels_on(layout, body, count=None):
    idx = np.flatnonzero(layout.bodies == body)
    return idx if count is None else idx[:count]
