"""Import recordings of a real hand (CSV or NPZ logs) into the demos HDF5 format.

**Joint order.** A log lists joints in its driver's order: slot i holds the project joint
``order.names[i]`` (``plant.joint_order``). ``--joint-order`` is a built-in order
(``project``, ``ros1``, ``drake_example``) or a file listing the 16 project joint names
(``joint_0`` .. ``joint_15``) in slot order (one per line, comma-separated, or a YAML list).

**CSV** (header row, one row per sample, comma-separated, SI units)::

    time                       s (optional; without it --rate gives t = i / rate)
    q_0 .. q_15                measured joint angles, rad, driver slots 0..15, or instead
    <joint name>               named columns: project names (joint_3) or the order's driver
                               names (ros1: joint_3.0) -- then the column order is irrelevant
    q_cmd_0 .. q_cmd_15        commanded angles, same conventions with prefix cmd_ for named
    or cmd_<joint name>        columns (optional; missing -> the measured angles are used)
    tactile_0 .. tactile_{3N-1}  N per taxel k, axis a at column 3k + a, axes (s1, s2, f_n)
    object_qw object_qx object_qy object_qz object_x object_y object_z   (optional)
    force_index force_middle force_ring force_thumb force_palm             (optional)

**NPZ** arrays: ``q`` or ``q_measured`` (T, 16) in driver slot order, ``q_commanded``
(T, 16) optional, ``joint_names`` (16,) optional (names of the q columns; overrides
``--joint-order``), ``tactile`` (T, N, 3) or (T, 3N), ``time`` (T,) or ``rate`` (scalar),
``object_pose`` (T, 7) and ``finger_force`` (T, 5) optional, ``labels`` (6,) optional.

**Time** is in seconds unless ``--time-unit ms|us`` says otherwise; a log whose mean sample
rate, read in that unit, lies outside 10 Hz - 10 kHz is refused (the unit is wrong), as is one
longer than an hour. **Angles** are radians: a value outside a joint's limits by more than
0.05 rad is refused.

Every channel is resampled to 100 Hz by linear interpolation on t = t_0 + k / 100,
k = 0 .. floor((t_end - t_0) 100). Missing finger forces are summed from the tactile normal
readings per finger; a missing object pose is stored as the identity pose at the origin with
attribute ``has_object_pose = False``.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from hybrid_ctrl import __version__
from learned_prior.demos import FINGER_FORCE_NAMES, RATE_HZ, Header, Trial, open_demos, trial_id, write_demos
from plant.allegro_figures import JOINT_NAMES, REVOLUTE_JOINTS
from plant.config import ConfigError, check_name, read_yaml
from plant.joint_order import JointOrder, available_joint_orders, joint_order
from plant.objects import label_class, labels_from_names, load_catalog
from plant.skin_layout import load_layout

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}  # --time-unit: seconds per unit of the time column
RATE_RANGE = (10.0, 10_000.0)  # Hz: a log's mean sample rate must lie here (else the unit is wrong)
MAX_DURATION = 3600.0  # s, the longest recording one trial may hold (resampled to 100 Hz)
ANGLE_TOLERANCE = 0.05  # rad a recorded angle may lie outside the joint's limits (encoder offsets)
POSE_COLUMNS = ("object_qw", "object_qx", "object_qy", "object_qz", "object_x", "object_y", "object_z")
FORCE_COLUMNS = tuple(f"force_{n}" for n in FINGER_FORCE_NAMES)


def load_joint_order(spec: str) -> JointOrder:
    """A built-in order name or a file of 16 project joint names in driver slot order."""
    if spec in available_joint_orders():
        return joint_order(spec)
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(spec, "joint-order", f"neither a built-in order ({', '.join(available_joint_orders())}) "
                                               f"nor a file")
    doc = read_yaml(path)
    if isinstance(doc, str):
        doc = doc.replace(",", " ").split()
    names = [str(n).strip() for n in (doc or [])]
    try:
        return JointOrder(path.stem, tuple(names))
    except ValueError:
        raise ConfigError(spec, "joint-order", f"expected the 16 names {JOINT_NAMES[0]}..{JOINT_NAMES[-1]} "
                                               f"once each, got {names}") from None


def read_csv(path: Path) -> Dict[str, np.ndarray]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    if len(rows) < 3:
        raise ConfigError(str(path), "", "expected a header row and at least 2 samples")
    header = [h.strip() for h in rows[0]]
    body = [row for row in rows[1:] if row]
    for line, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise ConfigError(str(path), f"line {line}", f"{len(row)} values but {len(header)} column names")
    try:
        data = np.array([[float(v) for v in row] for row in body], float)
    except ValueError as error:
        raise ConfigError(str(path), "", f"non-numeric value: {error}") from None
    return {name: data[:, i] for i, name in enumerate(header)}


def _joints(cols: Dict[str, np.ndarray], order: JointOrder, positional: str, named: str) -> Optional[np.ndarray]:
    """(T, 16) in project order from positional slot columns or named columns; None if absent."""
    slots = [f"{positional}{i}" for i in range(16)]
    if all(s in cols for s in slots):
        return order.perm, np.stack([cols[s] for s in slots], 1)
    for names in (JOINT_NAMES, order.driver_names or ()):
        if names and all(f"{named}{n}" in cols for n in names):
            values = np.stack([cols[f"{named}{n}"] for n in names], 1)
            perm = np.arange(16) if names is JOINT_NAMES else order.perm
            return perm, values
    return None


def _to_project(found) -> Optional[np.ndarray]:
    if found is None:
        return None
    perm, driver = found
    out = np.empty_like(driver)
    out[:, perm] = driver
    return out


def columns_from_csv(cols: Dict[str, np.ndarray], order: JointOrder, source: str) -> Dict[str, np.ndarray]:
    q = _to_project(_joints(cols, order, "q_", ""))
    if q is None:
        raise ConfigError(source, "joints", "no joint columns: expected q_0..q_15 or 16 named joint columns "
                                            f"({JOINT_NAMES[0]}.. or the order's driver names)")
    out = {"q_measured": q, "q_commanded": _to_project(_joints(cols, order, "q_cmd_", "cmd_"))}
    taxel_cols = sorted((c for c in cols if c.startswith("tactile_")), key=lambda c: int(c.split("_")[1]))
    if not taxel_cols or len(taxel_cols) % 3 or [int(c.split("_")[1]) for c in taxel_cols] != list(range(len(taxel_cols))):
        raise ConfigError(source, "tactile", "expected columns tactile_0 .. tactile_{3N-1}")
    out["tactile"] = np.stack([cols[c] for c in taxel_cols], 1)
    out["time"] = cols.get("time")
    out["object_pose"] = np.stack([cols[c] for c in POSE_COLUMNS], 1) if all(c in cols for c in POSE_COLUMNS) else None
    out["finger_force"] = np.stack([cols[c] for c in FORCE_COLUMNS], 1) if all(c in cols for c in FORCE_COLUMNS) else None
    return out


def columns_from_npz(path: Path, order: JointOrder) -> Dict[str, np.ndarray]:
    try:
        z = dict(np.load(path, allow_pickle=False))
    except Exception as error:  # numpy raises several kinds for a bad archive
        raise ConfigError(str(path), "", f"not a readable .npz archive: {error}") from None
    q = z.get("q", z.get("q_measured"))
    if q is None or "tactile" not in z:
        raise ConfigError(str(path), "", f"expected arrays q (or q_measured) and tactile; found {sorted(z)}")
    if "joint_names" in z:
        names = [str(n) for n in z["joint_names"]]
        driver = list(order.driver_names or ())
        try:
            perm = np.array([JOINT_NAMES.index(n) if n in JOINT_NAMES else order.perm[driver.index(n)] for n in names])
            assert sorted(perm.tolist()) == list(range(16))
        except (ValueError, AssertionError):
            raise ConfigError(str(path), "joint_names", f"not a permutation of the 16 joints: {names}") from None
    else:
        perm = order.perm

    def project(a):
        if a is None:
            return None
        a = np.asarray(a, float)
        if a.ndim != 2 or a.shape[1] != 16:
            raise ConfigError(str(path), "q", f"expected (T, 16), got {a.shape}")
        out = np.empty_like(a)
        out[:, perm] = a
        return out

    tactile = np.asarray(z["tactile"], float)
    out = {"q_measured": project(q), "q_commanded": project(z.get("q_commanded")),
           "tactile": tactile.reshape(len(tactile), -1), "time": z.get("time"),
           "object_pose": z.get("object_pose"), "finger_force": z.get("finger_force")}
    if "rate" in z:
        out["rate"] = float(z["rate"])
    if "labels" in z:
        out["labels"] = np.asarray(z["labels"], float)
    return out


def resample_uniform(time: np.ndarray, channels: Dict[str, np.ndarray], rate: float = RATE_HZ) -> tuple:
    """Linear interpolation of every (T, ...) channel onto t_0 + k / rate; returns (t - t_0, channels)."""
    grid = time[0] + np.arange(int(np.floor((time[-1] - time[0]) * rate + 1e-9)) + 1) / rate
    out = {}
    for name, a in channels.items():
        flat = a.reshape(len(time), -1)
        out[name] = np.stack([np.interp(grid, time, flat[:, j]) for j in range(flat.shape[1])], 1).reshape(
            (len(grid),) + a.shape[1:])
    return grid - time[0], out


def _seconds(time, rate: Optional[float], samples: int, time_unit: str, source: str) -> np.ndarray:
    """The log's sample times in seconds: its time column in ``time_unit``, or ``i / rate``;
    refused unless strictly increasing at a mean rate in :data:`RATE_RANGE` and at most
    :data:`MAX_DURATION` long."""
    if time is None:
        if not rate:
            raise ConfigError(source, "rate", "no time column/array: give --rate HZ")
        time, time_unit = np.arange(samples) / float(rate), "s"
    if time_unit not in TIME_UNITS:
        raise ConfigError(source, "--time-unit", f"expected one of {', '.join(TIME_UNITS)}, got {time_unit!r}")
    time = np.asarray(time, float) * TIME_UNITS[time_unit]
    if samples < 2 or not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
        raise ConfigError(source, "time", "must be finite and strictly increasing, with at least 2 samples")
    span = time[-1] - time[0]
    mean_rate = (samples - 1) / span
    if not RATE_RANGE[0] <= mean_rate <= RATE_RANGE[1]:
        raise ConfigError(source, "time", f"the samples come at {mean_rate:.4g} Hz read in {time_unit}, outside "
                                          f"{RATE_RANGE[0]:g}-{RATE_RANGE[1]:g} Hz: is --time-unit (s, ms, us) right?")
    if span > MAX_DURATION:
        raise ConfigError(source, "time", f"the recording spans {span:.4g} s, at most {MAX_DURATION:g} s per trial")
    return time


def _check_angles(q: np.ndarray, source: str, name: str) -> None:
    """Refuse joint angles (T, 16) rad outside the joint limits by more than :data:`ANGLE_TOLERANCE`."""
    lower = np.array([j.lower for j in REVOLUTE_JOINTS]) - ANGLE_TOLERANCE
    upper = np.array([j.upper for j in REVOLUTE_JOINTS]) + ANGLE_TOLERANCE
    bad = ~np.isfinite(q) | (q < lower) | (q > upper)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise ConfigError(source, name, f"{int(bad.sum())} value(s) outside the joint limits, first "
                                        f"{JOINT_NAMES[j]} = {float(q[k, j])!r} rad at sample {k} (limits "
                                        f"[{lower[j] + ANGLE_TOLERANCE:.3f}, {upper[j] - ANGLE_TOLERANCE:.3f}]): "
                                        f"angles must be in radians")


def recording_to_trial(cols: Dict[str, np.ndarray], tid: str, layout, labels: Sequence[float], rate: Optional[float],
                       source: str, attrs: dict, time_unit: str = "s") -> Trial:
    """One imported recording -> a demos.Trial at 100 Hz in project joint order (``source``
    names the input in errors)."""

    q = cols["q_measured"]
    T = len(q)
    time = _seconds(cols.get("time"), cols.get("rate", rate), T, time_unit, source)
    _check_angles(q, source, "q_measured")
    if cols.get("q_commanded") is not None:
        _check_angles(cols["q_commanded"], source, "q_commanded")
    tactile = np.asarray(cols["tactile"], float)
    if tactile.shape != (T, 3 * layout.num_taxels):
        raise ConfigError(source, "tactile", f"expected {3 * layout.num_taxels} values per sample for layout "
                                             f"{layout.name} ({layout.num_taxels} taxels x 3), got {tactile.shape[1:]}")
    tactile = tactile.reshape(T, layout.num_taxels, 3)
    channels = {"q_measured": q, "q_commanded": cols["q_commanded"] if cols.get("q_commanded") is not None else q,
                "tactile": tactile}
    has_pose = cols.get("object_pose") is not None
    channels["object_pose"] = (np.asarray(cols["object_pose"], float) if has_pose
                               else np.tile([1.0, 0, 0, 0, 0, 0, 0], (T, 1)))
    fingers = np.asarray(layout.fingers)
    channels["finger_force"] = (np.asarray(cols["finger_force"], float) if cols.get("finger_force") is not None
                                else np.stack([tactile[:, fingers == f, 2].sum(1) for f in FINGER_FORCE_NAMES], 1))
    for name, a in channels.items():
        if len(a) != T:
            raise ConfigError(source, name, f"has {len(a)} samples, the joints {T}")
    t, res = resample_uniform(time, channels)
    if has_pose:
        res["object_pose"][:, :4] /= np.linalg.norm(res["object_pose"][:, :4], axis=1, keepdims=True)
    labels = np.asarray(labels, float)
    return Trial(tid, t, res["q_measured"], res["q_commanded"], res["tactile"], labels, res["object_pose"],
                 res["finger_force"], {**attrs, "label_class": label_class(labels), "has_object_pose": has_pose,
                                       "has_commanded": cols.get("q_commanded") is not None,
                                       "original_rate_hz": float((T - 1) / (time[-1] - time[0])),
                                       "success": True, "attempt": 0, "version": __version__})


def import_recordings(inputs: Sequence, fmt: str, joint_order_spec: str, obj: str, out, layout_name="paper-384",
                      labels: Optional[str] = None, rate: Optional[float] = None, catalog=None,
                      time_unit: str = "s") -> List[str]:
    """Convert ``inputs`` and add them to ``out`` -> the new trial ids. Every input is converted
    and checked before ``out`` is touched, and ``out`` is rewritten atomically: a failed import
    leaves it as it was."""
    check_name(obj, "import-demos", "--object")
    if fmt not in ("csv", "npz"):
        raise ConfigError("import-demos", "format", f"expected csv or npz, got {fmt!r}")
    layout = load_layout(layout_name)
    order = load_joint_order(joint_order_spec)
    label_values = None
    if labels:
        label_values = labels_from_names([s.strip() for s in labels.split(",") if s.strip()], "--labels")
    elif obj in load_catalog(catalog).objects:
        label_values = load_catalog(catalog).get(obj).labels
    out = Path(out)
    if out.is_file():
        existing = open_demos(out, layout)
        header, ids = existing.header, existing.ids
    else:
        header, ids = Header.from_layout(layout, version=__version__, source="import"), []
    taken = [int(i.split("/")[1]) for i in ids if i.split("/")[0] == obj]
    k = max(taken, default=-1) + 1
    trials = []
    for n, path in enumerate(inputs):
        path = Path(path)
        if not path.is_file():
            raise ConfigError(str(path), "", "no such file")
        cols = columns_from_csv(read_csv(path), order, str(path)) if fmt == "csv" else columns_from_npz(path, order)
        values = cols.pop("labels", label_values)
        if values is None:
            raise ConfigError(str(path), "labels", f"object {obj!r} is not in the catalog and the log has no "
                                                   f"labels: give --labels")
        attrs = {"object": obj, "trial": k + n, "joint_order": order.name, "source": f"import:{fmt}:{path.name}"}
        trials.append(recording_to_trial(cols, trial_id(obj, k + n), layout, values, rate, str(path), attrs,
                                         time_unit))
    write_demos(out, header, trials, base=[out] if out.is_file() else [])
    return [t.id for t in trials]
