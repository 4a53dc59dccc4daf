"""Scenarios: one run's setup as a dataclass, loaded from YAML with Drake's ``yaml_load_typed``.

A scenario file names only what differs from the defaults, for example::

    station:
      object: sponge
      contact_model: hydroelastic_with_fallback
    randomization: {position_range: 0.01, seed: 3}
    duration: 6.0

Unknown keys, wrong types and unknown names are errors naming the file, key and value.

``safety`` (:class:`safety_qp.config.SafetyConfig`) puts the OSQP filter between the controller and the station;
``controller_labels_override`` gives the controller (the scripted demonstrator's grip plan) other
labels than the object's, as ``safety.labels_override`` does for the filter (the wrong-label test);
``controller: policy`` drives the hand with the learned prior (:class:`learned_prior.policy.PolicySystem`,
configured by ``policy``: :class:`learned_prior.config.PolicyConfig`) instead of the scripted demonstrator;
``station_type: hardware`` drives the hand over LCM (``hardware``: channels, rates, watchdog,
see :class:`plant.hardware_station.HardwareConfig`) instead of the sim station; ``emulator``
is read by ``hybrid-ctrl emulate-hardware`` only; ``station.pull``
(:class:`plant.object_pull.ObjectPullConfig`) pulls the object during the hold (sim only).
Paths (``safety.limits``, like ``station.catalog``) are relative to the working directory.
"""


import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np

from hybrid_ctrl.expert import ExpertConfig
from hybrid_ctrl.scripted import ScriptedGraspConfig
from learned_prior.config import PolicyConfig, policy_checkpoint, validate_policy  # noqa: F401 (re-exported)
from learned_prior.config import TRAINED_PERIOD, LabelEstimatorConfig, estimator_checkpoint
from plant.config import ConfigError, bounded, check_ranges, load_typed
from plant.hardware_emulator import EmulatorConfig
from plant.hardware_station import HardwareConfig
from plant.object_pull import DIRECTIONS
from plant.objects import SHAPES, ObjectSpec, labels_from_names, load_catalog
from plant.skin_layout import available_layouts, load_layout
from plant.station import CONTACT_MODELS, StationConfig
from safety_qp.config import SafetyConfig, validate_safety  # noqa: F401 (re-exported)
from safety_qp.limits import load_limits
from sims import scenario_path

CONTROLLERS = ("scripted", "policy", "expert")
LABEL_SOURCES = ("given", "estimated", "unknown")
STATION_TYPES = ("sim", "hardware")
MAX_DURATION = 600.0  # s, the longest episode a scenario may ask for
MAX_STEPS = 1_000_000  # simulation steps (duration / station.time_step) one episode may take


@dataclass
class PoseRandomization:
    """Initial object pose: uniform in +-position_range (x, y) and +-yaw around the nominal.

    Cylinders stay roughly aligned with the hand (the paper's setup): their yaw range is
    ``cylinder_yaw_range``; every other shape uses ``yaw_range``.
    """

    enabled: bool = True
    position_range: float = bounded(0.01, 0.0, 0.05, "m")
    cylinder_yaw_range: float = bounded(10.0, 0.0, 180.0, "deg")
    yaw_range: float = bounded(30.0, 0.0, 180.0, "deg")
    seed: int = bounded(0, 0, 2**32 - 1)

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
    policy: PolicyConfig = field(default_factory=PolicyConfig)  # read when controller is "policy"
    control_period: float = bounded(0.01, 1e-4, 0.1, "s")  # 100 Hz, the paper's rate
    duration: float = bounded(8.0, 0.0, MAX_DURATION, "s", low_open=True)
    meshcat: bool = False  # keep a live Meshcat server (localhost) during the run
    recording: bool = True  # write recording.html
    output_dir: str = "runs/latest"
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    # label names the controller plans with instead of the object's, one of each pair (e.g.
    # [heavy, hard, slippery]: the demonstrator squeezes as for a heavy, hard, slippery object);
    # empty: the object's labels. The filter's labels are safety.labels_override.
    controller_labels_override: List[str] = field(default_factory=list)
    # where the filter's and the policy's labels come from: "given" (the catalog's, a constant
    # source), "estimated" (learned_prior.label_system: from touch, by label_estimator's checkpoint)
    # or "unknown" (nobody is told: the filter 0.5 for every label, the cautious row over all
    # classes; the policy label_estimator.unsure, or 0.5)
    labels: str = "given"
    label_estimator: LabelEstimatorConfig = field(default_factory=LabelEstimatorConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)  # the state-feedback expert's thresholds
    # s; > 0: the scenario's controller drives until then, the expert (hybrid_ctrl.expert) after,
    # behind the filter when the scenario has one (sim only)
    takeover: float = bounded(0.0, 0.0, MAX_DURATION, "s")
    # record the expert's label for each visited state (its command label_horizon ahead along its
    # own answer) as the trajectory's q_commanded (the labels of a DAgger rollout; sim only)
    expert_labels: bool = False
    station_type: str = "sim"  # "sim": physics; "hardware": LCM ports of the real hand (or the emulator)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)  # read by `hybrid-ctrl emulate-hardware`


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
    check_ranges(scenario, source)
    if scenario.control_period < st.time_step * (1 - 1e-9):
        raise ConfigError(source, "control_period",
                          f"must be at least station.time_step ({st.time_step}), got {scenario.control_period}")
    ratio = scenario.control_period / st.time_step
    if abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(source, "control_period",
                          f"must be a multiple of station.time_step ({st.time_step}), got {scenario.control_period}")
    if scenario.duration / st.time_step > MAX_STEPS:
        raise ConfigError(source, "duration", f"{scenario.duration} s at station.time_step {st.time_step} s is "
                                              f"{scenario.duration / st.time_step:.0f} steps; at most {MAX_STEPS}")
    if len(st.object_position) != 2:
        raise ConfigError(source, "station.object_position", f"expected [x, y], got {st.object_position!r}")
    validate_safety(scenario.safety, source)
    _check_limits_objects(scenario, catalog, source)
    if scenario.controller == "policy":
        _validate_policy(scenario, source)
    if scenario.controller_labels_override:
        labels_from_names(scenario.controller_labels_override, source, "controller_labels_override")
    _validate_label_source(scenario, source)
    _validate_hardware(scenario, source)
    for key in ("expert_labels", "takeover"):
        if getattr(scenario, key) and scenario.station_type != "sim":
            raise ConfigError(source, key, "needs the sim station (the expert reads the object's pose)")
    if scenario.controller == "expert" and scenario.takeover > 0:
        raise ConfigError(source, "takeover", f"the expert already drives (controller: expert), got {scenario.takeover}")
    _validate_scripted(scenario.scripted, source)
    _validate_pull(scenario, source)
    return scenario


def _validate_label_source(scenario: Scenario, source: str) -> None:
    """``labels``: given, estimated or unknown; the last two take no label override, and
    estimated needs a readable estimator checkpoint for the station's skin layout and the
    estimator's 10 ms period."""
    if scenario.labels not in LABEL_SOURCES:
        raise ConfigError(source, "labels", f"expected one of {', '.join(LABEL_SOURCES)}, got {scenario.labels!r}")
    est = scenario.label_estimator
    if est.confirm_ticks < 1:
        raise ConfigError(source, "label_estimator.confirm_ticks", f"expected an integer >= 1, got {est.confirm_ticks!r}")
    if est.unsure:
        labels_from_names(est.unsure, source, "label_estimator.unsure")
    if scenario.labels == "given":
        return
    for key in ("controller_labels_override", "safety.labels_override"):
        value = scenario.controller_labels_override if key.startswith("controller") else scenario.safety.labels_override
        if value:
            raise ConfigError(source, key, f"labels: {scenario.labels} tells no one the object's labels; an "
                                           f"override {value!r} contradicts it (use labels: given)")
    if scenario.labels == "unknown":
        return
    if abs(scenario.control_period - TRAINED_PERIOD) > 1e-9:
        raise ConfigError(source, "control_period", f"labels: estimated runs the estimator at the "
                                                    f"{TRAINED_PERIOD} s it was trained at, got {scenario.control_period}")
    from learned_prior.checkpoint import CheckpointError
    from learned_prior.label_estimator import read_estimator

    path = estimator_checkpoint(est)
    try:
        ckpt = read_estimator(path, cached=True)  # the system built next gets the same dict
    except CheckpointError as error:
        raise ConfigError(source, "label_estimator.checkpoint", str(error)) from None
    layout = station_layout_name(scenario)
    fingerprint = load_layout(layout).fingerprint
    if ckpt["layout"]["fingerprint"] != fingerprint:
        raise ConfigError(source, "label_estimator.checkpoint",
                          f"{path} was trained for skin layout {ckpt['layout']['name']!r}, the station has {layout!r}")


def _validate_pull(scenario: Scenario, source: str) -> None:
    """``station.pull``: a known direction; when enabled, the sim station and an onset before
    the episode's end (its ranges are :func:`plant.config.check_ranges`')."""
    pull = scenario.station.pull
    if pull.direction not in DIRECTIONS:
        raise ConfigError(source, "station.pull.direction",
                          f"unknown direction {pull.direction!r}; known: {', '.join(DIRECTIONS)}")
    if not pull.enabled:
        return
    if scenario.station_type != "sim":
        raise ConfigError(source, "station.pull.enabled",
                          f"needs the sim station (a force on the simulated object), got station_type "
                          f"{scenario.station_type!r}")
    if pull.onset >= scenario.duration:
        raise ConfigError(source, "station.pull.onset",
                          f"must be before the episode's end (duration {scenario.duration} s), got {pull.onset}")


def _validate_scripted(scripted: ScriptedGraspConfig, source: str) -> None:
    for key in ("command_noise", "command_noise_time"):
        value = getattr(scripted, key)
        if not value >= 0:
            raise ConfigError(source, f"scripted.{key}", f"expected a number >= 0, got {value!r}")
    for k, shape in enumerate(scripted.power_wrap_shapes):
        if shape not in SHAPES:
            raise ConfigError(source, f"scripted.power_wrap_shapes[{k}]",
                              f"expected one of {', '.join(SHAPES)}, got {shape!r}")


def station_layout_name(scenario: Scenario) -> str:
    """The skin layout the scenario's station has: ``hardware.skin_layout`` (else the
    station's) on the hardware station, ``station.skin_layout`` in simulation."""
    if scenario.station_type == "hardware":
        return scenario.hardware.skin_layout or scenario.station.skin_layout
    return scenario.station.skin_layout


def use_catalog(scenario: Scenario, catalog) -> Scenario:
    """``scenario`` with ``station.catalog = catalog``; a catalog without the scenario's object
    (a drawn one) puts its first object there, since validation needs one of its own and the
    commands that run trials set the object per trial."""
    scenario.station.catalog = str(catalog)
    names = load_catalog(scenario.station.catalog).names()
    if scenario.station.object not in names:
        scenario.station.object = names[0]
    return scenario


def apply_labels(scenario: Scenario, labels: Optional[str] = None, checkpoint: Optional[str] = None,
                 unsure: Optional[List[str]] = None, hold: Optional[float] = None) -> Scenario:
    """``scenario`` with those of ``labels``, ``label_estimator.checkpoint``, ``.unsure`` and
    ``.hold`` that are given (not None) replaced."""
    if labels is not None:
        scenario.labels = labels
    if checkpoint is not None:
        scenario.label_estimator.checkpoint = str(checkpoint)
    if unsure is not None:
        scenario.label_estimator.unsure = list(unsure)
    if hold is not None:
        scenario.label_estimator.hold = float(hold)
    return scenario


def _validate_policy(scenario: Scenario, source: str) -> None:
    validate_policy(scenario.policy, station_layout_name(scenario), source)


def _validate_hardware(scenario: Scenario, source: str) -> None:
    if scenario.station_type not in STATION_TYPES:
        raise ConfigError(source, "station_type",
                          f"unknown station type {scenario.station_type!r}; known: {', '.join(STATION_TYPES)}")
    for key, config in (("hardware", scenario.hardware), ("emulator", scenario.emulator)):
        try:
            config.validate()
        except KeyError as error:  # the joint order's lookup: "unknown driver joint order ..."
            raise ConfigError(source, f"{key}.driver_joint_order", str(error.args[0])) from error
        except ValueError as error:  # "hardware.publish_offset must be ...": split off the key
            match = re.match(rf"({key}\.[\w.\[\]]+?):?\s+(.*)$", str(error), re.S)
            sub, message = match.groups() if match else (key, str(error))
            raise ConfigError(source, sub, message) from error
    hw = scenario.hardware
    if scenario.station_type != "hardware":
        return
    if abs(hw.control_period - scenario.control_period) > 1e-9:
        raise ConfigError(source, "hardware.control_period",
                          f"must equal control_period ({scenario.control_period}) in hardware mode, "
                          f"got {hw.control_period}")
    if abs(hw.hand_height - scenario.station.hand_height) > 1e-9:
        raise ConfigError(source, "hardware.hand_height",
                          f"must equal station.hand_height ({scenario.station.hand_height}) in hardware "
                          f"mode (the demonstrator plans with the station's), got {hw.hand_height}")


def _check_limits_objects(scenario: Scenario, catalog, source: str) -> None:
    """Every per-object override in the filter's limits table names an object of the built-in
    catalog or of the scenario's (a misspelt name would silently never apply)."""
    if not scenario.safety.enabled and not scenario.safety.limits:
        return
    table = load_limits(scenario.safety.limits or None)
    known = set(catalog.objects) | set(load_catalog().objects)
    for name in table.objects:
        if name not in known:
            raise ConfigError(table.source, f"objects.{name}", f"no such object in the built-in catalog or "
                                                               f"{catalog.source}: a misspelt name never applies")


def load_scenario(path: Optional[Path | str] = None, check: bool = True) -> Scenario:
    """A scenario from YAML (defaults for every missing key); None gives the shipped default.
    ``check``: :func:`validate` it (a caller that changes fields first validates after)."""
    path = Path(path) if path is not None else scenario_path("default")
    scenario = load_typed(path, Scenario)
    return validate(scenario, str(path)) if check else scenario
