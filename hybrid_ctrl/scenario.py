"""Scenarios: one run's setup as a dataclass, loaded from YAML with Drake's ``yaml_load_typed``.

A scenario file names only what differs from the defaults, for example::

    station:
      object: sponge
      contact_model: hydroelastic_with_fallback
    randomization: {position_range: 0.01, seed: 3}
    duration: 6.0

Unknown keys, wrong types and unknown names are errors naming the file, key and value.
"""


from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from plant.config import ConfigError, load_typed
from plant.objects import ObjectSpec, load_catalog
from plant.skin_layout import available_layouts
from plant.station import CONTACT_MODELS, StationConfig
from hybrid_ctrl.scripted import ScriptedGraspConfig

CONTROLLERS = ("scripted",)


@dataclass
class PoseRandomization:
    """Initial object pose: uniform in +-position_range (x, y) and +-yaw around the nominal.

    Cylinders stay roughly aligned with the hand (the paper's setup): their yaw range is
    ``cylinder_yaw_range``; every other shape uses ``yaw_range``.
    """

    enabled: bool = True
    position_range: float = 0.01  # m
    cylinder_yaw_range: float = 10.0  # deg
    yaw_range: float = 30.0  # deg
    seed: int = 0

    def sample(self, spec: ObjectSpec, nominal_xy, nominal_yaw: float, trial: int = 0):
        """(x, y, yaw_deg) for trial ``trial``; reproducible from (seed, trial)."""
        if not self.enabled:
            return float(nominal_xy[0]), float(nominal_xy[1]), float(nominal_yaw)
        rng = np.random.default_rng([self.seed, trial])
        dx, dy = rng.uniform(-self.position_range, self.position_range, 2)
        yaw = self.cylinder_yaw_range if spec.shape == "cylinder" else self.yaw_range
        return (float(nominal_xy[0] + dx), float(nominal_xy[1] + dy),
                float(nominal_yaw + rng.uniform(-yaw, yaw)))


@dataclass
class Scenario:
    """Everything one episode needs; every field has a working default."""

    station: StationConfig = field(default_factory=StationConfig)
    randomization: PoseRandomization = field(default_factory=PoseRandomization)
    controller: str = "scripted"
    scripted: ScriptedGraspConfig = field(default_factory=ScriptedGraspConfig)
    control_period: float = 0.01  # s (100 Hz, the paper's rate)
    duration: float = 8.0  # s
    meshcat: bool = False  # keep a live Meshcat server (localhost) during the run
    recording: bool = True  # write recording.html
    output_dir: str = "runs/latest"


def validate(scenario: Scenario, source: str = "<scenario>") -> Scenario:
    """Check names and ranges the schema cannot (object, layout, contact model, periods)."""
    st = scenario.station
    if st.contact_model not in CONTACT_MODELS:
        raise ConfigError(source, "station.contact_model",
                          f"unknown contact model {st.contact_model!r}; known: {', '.join(CONTACT_MODELS)}")
    if st.skin_layout not in available_layouts() and not Path(st.skin_layout).is_file():
        raise ConfigError(source, "station.skin_layout",
                          f"unknown layout {st.skin_layout!r}; built-in: {', '.join(available_layouts())}, or a file path")
    catalog = load_catalog(st.catalog or None)
    if st.object not in catalog.objects:
        raise ConfigError(source, "station.object",
                          f"unknown object {st.object!r}; known: {', '.join(catalog.objects)}")
    if scenario.controller not in CONTROLLERS:
        raise ConfigError(source, "controller",
                          f"unknown controller {scenario.controller!r}; known: {', '.join(CONTROLLERS)}")
    for key, value in (("station.time_step", st.time_step), ("control_period", scenario.control_period),
                       ("duration", scenario.duration), ("station.skin.rate", st.skin.rate)):
        if not value > 0:
            raise ConfigError(source, key, f"expected a positive number, got {value!r}")
    ratio = scenario.control_period / st.time_step
    if abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(source, "control_period",
                          f"must be a multiple of station.time_step ({st.time_step}), got {scenario.control_period}")
    if len(st.object_position) != 2:
        raise ConfigError(source, "station.object_position", f"expected [x, y], got {st.object_position!r}")
    return scenario


def load_scenario(path: Optional[Path | str] = None) -> Scenario:
    """A scenario from YAML (defaults for every missing key); None gives the shipped default."""
    from sims import scenario_path

    if path is None:
        path = scenario_path("default")
    path = Path(path)
    return validate(load_typed(path, Scenario), str(path))
