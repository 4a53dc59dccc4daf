"""Demonstration datasets: one HDF5 file, one group per trial, readable with plain h5py.

Layout of a file (``format = "hybrid-ctrl-demos"``, ``format_version = 1``)::

    /                       attrs: format, format_version, rate_hz (100), layout_name,
                                   layout_fingerprint, num_taxels, joint_names (16),
                                   label_names (6), finger_force_names (5),
                                   object_pose_fields (7), tactile_axes (3), plus free
                                   metadata (version, seed, scenario, ...)
    /layout/yaml            the skin layout YAML text (scalar string)
    /layout/positions       (N, 3) float64, taxel positions in their body frames, m
    /layout/normals         (N, 3) float64, outward unit normals, body frames
    /layout/bodies|fingers|segments|patches   (N,) strings
    /trials/<object>/<kkkk> one trial (e.g. /trials/sponge/0003, id "sponge/0003")
        time          (T,)      float64  s, from 0, uniform at 1/rate_hz
        q_measured    (T, 16)   float64  rad, joint_0..joint_15 (index, middle, ring, thumb)
        q_commanded   (T, 16)   float64  rad, same order (= q_measured where none recorded); with
                                         noise injection (scripted.command_noise) the
                                         demonstrator's undisturbed command
        tactile       (T, N, 3) float32  N per taxel (s1, s2, f_n): shear t1, shear t2, normal
        labels        (6,)      float64  0/1 in label_names order
        object_pose   (T, 7)    float64  [qw qx qy qz x y z] in the world (identity pose at
                                         the origin when unknown: attr has_object_pose False)
        finger_force  (T, 5)    float64  N, total normal force on index, middle, ring, thumb, palm
        attrs: object, label_class, trial, attempt, success, source, complete (written last),
               and per-trial metadata (draw, seed, scenario, palm_distance, ...; a value that
               is not a scalar is stored as strict JSON text, NaN and inf as null)
        (datasets are chunked with a Fletcher-32 checksum; 2-D and 3-D ones gzip-compressed)

**Atomicity.** Every write goes to ``.<name>.tmp-<pid>`` in the same folder, is flushed,
fsync'ed and then ``os.replace``'d over the target, so a reader sees either the old file or
the new one, never a half-written trial. Appending therefore rewrites the file
(:func:`merge_demos` copies the existing groups' stored chunks, no decoding); collection keeps
one small single-trial file per finished trial and merges them (see ``hybrid_ctrl.collect``).

Errors are :class:`DemoFormatError` with the file, the trial and the problem. A trial without
``complete`` (never finished, or a group that is not a trial) is skipped with an
:class:`IncompleteTrialWarning` naming the file and the trial, so the finished trials beside it
stay readable (a rewrite, :func:`write_demos` with the file as a base, leaves it out); a
*complete* trial that is damaged is an error. Object names become HDF5 groups and file names,
so :func:`trial_id` and writing accept only :data:`plant.config.NAME_PATTERN` names.
"""

from __future__ import annotations

import os
import re
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Optional, Sequence

import h5py
import numpy as np

from plant.config import check_name
from plant.plausibility import first_implausible, load_plausibility
from plant.jsonio import dumps

FORMAT = "hybrid-ctrl-demos"
FORMAT_VERSION = 1
RATE_HZ = 100.0
# Format constants (equal to plant.allegro_figures.JOINT_NAMES, plant.objects.LABEL_NAMES and
# hybrid_ctrl.episode.FINGER_FORCE_ORDER; the tests check it).
JOINT_NAMES = tuple(f"joint_{i}" for i in range(16))
LABEL_NAMES = ("light", "heavy", "hard", "soft", "non_slippery", "slippery")
FINGER_FORCE_NAMES = ("index", "middle", "ring", "thumb", "palm")
OBJECT_POSE_FIELDS = ("qw", "qx", "qy", "qz", "x", "y", "z")
TACTILE_AXES = ("s1", "s2", "fn")
ARRAYS = ("time", "q_measured", "q_commanded", "tactile", "labels", "object_pose", "finger_force")
_ROOT_KEYS = ("format", "format_version", "rate_hz", "layout_name", "layout_fingerprint", "num_taxels",
              "joint_names", "label_names", "finger_force_names", "object_pose_fields", "tactile_axes")


class IncompleteTrialWarning(UserWarning):
    """A trial group without ``complete=True`` was skipped."""


class DemoFormatError(ValueError):
    """A demonstration file is missing, unreadable or does not follow the format."""

    def __init__(self, path, problem: str, trial: Optional[str] = None):
        self.path, self.trial, self.problem = str(path), trial, problem
        where = f"{path}: trial {trial}" if trial else str(path)
        super().__init__(f"{where}: {problem}")


@dataclass
class Header:
    """Root metadata: the skin layout (name, fingerprint, YAML and taxel geometry) and more."""

    layout_name: str
    layout_fingerprint: str
    num_taxels: int
    layout_yaml: str = ""
    geometry: Dict[str, np.ndarray] = field(default_factory=dict)  # positions, normals, bodies, ...
    rate_hz: float = RATE_HZ
    attrs: Dict[str, object] = field(default_factory=dict)  # version, seed, scenario, ...

    @classmethod
    def from_layout(cls, layout, **attrs) -> "Header":
        """From a ``plant.skin_layout.SkinLayout`` (duck-typed)."""
        geometry = {"positions": np.asarray(layout.positions, float), "normals": np.asarray(layout.normals, float),
                    "bodies": np.asarray(layout.bodies, str), "fingers": np.asarray(layout.fingers, str),
                    "segments": np.asarray(layout.segments, str), "patches": np.asarray(layout.patches, str)}
        return cls(layout.name, layout.fingerprint, layout.num_taxels, layout.to_yaml(), geometry, attrs=attrs)


@dataclass
class Trial:
    """One demonstration; arrays as in the module docstring, ``attrs`` its metadata."""

    id: str
    time: np.ndarray
    q_measured: np.ndarray
    q_commanded: np.ndarray
    tactile: np.ndarray
    labels: np.ndarray
    object_pose: np.ndarray
    finger_force: np.ndarray
    attrs: Dict[str, object] = field(default_factory=dict)

    @property
    def object(self) -> str:
        return str(self.attrs.get("object", self.id.split("/")[0]))

    def arrays(self) -> Dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAYS}


def trial_id(obj: str, k: int) -> str:
    """``"<obj>/<kkkk>"``, e.g. ``"sponge/0003"``: ``obj`` a :func:`plant.config.check_name` name
    (a ConfigError naming it otherwise), ``k`` >= 0."""
    check_name(obj, "trial id", "object")
    if isinstance(k, bool) or int(k) != k or k < 0:
        raise ValueError(f"trial id: index: expected an integer >= 0, got {k!r}")
    return f"{obj}/{int(k):04d}"


def check_trial_id(path, tid) -> None:
    """DemoFormatError unless ``tid`` is ``"<name>/<digits>"`` with a :func:`trial_id` object name."""
    obj, _, slot = str(tid).partition("/")
    try:
        check_name(obj, str(path), f"trial {tid!r}")
    except ValueError:
        raise DemoFormatError(path, f"expected an id OBJECT/NNNN with OBJECT of letters, digits, '_', '.', '-' "
                                    f"(no '/', no '..'), got {tid!r}", str(tid)) from None
    if not re.fullmatch(r"[0-9]{1,9}", slot):
        raise DemoFormatError(path, f"expected an id OBJECT/NNNN with a number after the '/', got {tid!r}", str(tid))


# ----------------------------------------------------------------------------- validation


def check_trial(path, tid: str, shapes: Dict[str, tuple], num_taxels: int, arrays=None) -> None:
    """Raise DemoFormatError unless ``shapes`` (and, given, the ``arrays``) follow the format."""
    missing = [n for n in ARRAYS if n not in shapes]
    if missing:
        raise DemoFormatError(path, f"missing dataset(s) {', '.join(missing)}", tid)
    if len(shapes["time"]) != 1 or shapes["time"][0] < 2:
        raise DemoFormatError(path, f"time: expected shape (T,) with T >= 2, got {shapes['time']}", tid)
    T = shapes["time"][0]
    expected = {"q_measured": (T, 16), "q_commanded": (T, 16), "tactile": (T, num_taxels, 3),
                "labels": (6,), "object_pose": (T, 7), "finger_force": (T, 5)}
    for name, shape in expected.items():
        if tuple(shapes[name]) != shape:
            raise DemoFormatError(path, f"{name}: expected shape {shape}, got {tuple(shapes[name])}", tid)
    if arrays is None:
        return
    for name in ARRAYS:
        bad = ~np.isfinite(arrays[name])
        if bad.any():
            first = np.argwhere(bad)[0].tolist()
            raise DemoFormatError(path, f"{name}: {int(bad.sum())} non-finite value(s) (NaN/inf), first at "
                                        f"index {first}", tid)
    if np.any(np.diff(arrays["time"]) <= 0):
        raise DemoFormatError(path, "time: not strictly increasing", tid)
    check_plausible(path, tid, arrays)
    labels = arrays["labels"]
    if not np.all(np.isin(labels, (0.0, 1.0))) or not np.all(labels[0::2] + labels[1::2] == 1):
        raise DemoFormatError(path, f"labels: expected one of each pair {LABEL_NAMES}, got {labels.tolist()}", tid)


def check_plausible(path, tid: str, arrays: Dict[str, np.ndarray], bounds=None) -> None:
    """Refuse finite values no hand measures (``plant/data/plausibility.yaml``): joint angles
    beyond the limits plus a margin, taxel forces, finger forces, object poses; the error names
    the trial, the array and the first index."""
    b = bounds or load_plausibility()
    checks = (("q_measured", b.q_low, b.q_high, "rad (joint limits + margin)"),
              ("q_commanded", b.q_low, b.q_high, "rad (joint limits + margin)"),
              ("tactile", -b.taxel_force_max, b.taxel_force_max, "N per taxel"),
              ("finger_force", -b.finger_force_max, b.finger_force_max, "N"),
              ("object_pose", np.r_[np.full(4, -1.001), np.full(3, -b.position_max)],
               np.r_[np.full(4, 1.001), np.full(3, b.position_max)], "(quaternion, m)"))
    for name, low, high, unit in checks:
        hit = first_implausible(arrays[name], low, high)
        if hit:
            index, value = hit
            lo = np.broadcast_to(low, np.shape(arrays[name]))[tuple(index)]
            hi = np.broadcast_to(high, np.shape(arrays[name]))[tuple(index)]
            raise DemoFormatError(path, f"{name}: implausible value {value:.4g} at index {index}, outside "
                                        f"[{lo:.4g}, {hi:.4g}] {unit} ({Path(b.source).name})", tid)


# ----------------------------------------------------------------------------- reading


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _attr(value):
    """An HDF5 attribute as plain Python (str, number, bool, list)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return [_attr(v) for v in value.tolist()] if value.dtype.kind in "OSU" else value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


@contextmanager
def _guard(path, tid: Optional[str] = None):
    """Turn any error from inside h5py (OSError, KeyError, AttributeError on a damaged
    object table, ...) into a DemoFormatError naming the file and trial."""
    try:
        yield
    except DemoFormatError:
        raise
    except Exception as error:  # h5py raises many kinds on damaged files
        raise DemoFormatError(path, f"unreadable (truncated or corrupt?): {type(error).__name__}: {error}",
                              tid) from None


def _open(path) -> h5py.File:
    path = Path(path)
    if not path.is_file():
        raise DemoFormatError(path, "no such file")
    try:
        return h5py.File(path, "r")
    except OSError as error:
        raise DemoFormatError(path, f"not a readable HDF5 file (truncated or corrupt?): {error}") from None


def _read_header(f: h5py.File, path) -> Header:
    attrs = {k: _attr(v) for k, v in f.attrs.items()}
    if attrs.get("format") != FORMAT:
        raise DemoFormatError(path, f"not a demonstration file (root attribute format is "
                                    f"{attrs.get('format')!r}, expected {FORMAT!r})")
    if attrs.get("format_version") != FORMAT_VERSION:
        raise DemoFormatError(path, f"format_version {attrs.get('format_version')!r} is not supported "
                                    f"(this reader reads {FORMAT_VERSION})")
    missing = [k for k in _ROOT_KEYS if k not in attrs]
    if missing:
        raise DemoFormatError(path, f"missing root attribute(s) {', '.join(missing)}")
    if tuple(attrs["joint_names"]) != JOINT_NAMES or tuple(attrs["label_names"]) != LABEL_NAMES:
        raise DemoFormatError(path, "joint_names or label_names differ from the format's")
    try:
        layout = f["layout"]
        geometry = {k: (layout[k][()].astype(str) if layout[k].dtype.kind in "OS" else layout[k][()])
                    for k in layout if k != "yaml"}
        yaml_text = _text(layout["yaml"][()])
    except (KeyError, OSError) as error:
        raise DemoFormatError(path, f"/layout is missing or unreadable: {error}") from None
    extra = {k: v for k, v in attrs.items() if k not in _ROOT_KEYS}
    return Header(attrs["layout_name"], attrs["layout_fingerprint"], int(attrs["num_taxels"]), yaml_text,
                  geometry, float(attrs["rate_hz"]), extra)


def _trial_groups(f: h5py.File, path) -> Dict[str, h5py.Group]:
    if "trials" not in f:
        raise DemoFormatError(path, "no /trials group")
    out = {}
    for obj, group in f["trials"].items():
        for k, trial in group.items():
            out[f"{obj}/{k}"] = trial
    return dict(sorted(out.items()))


def _read_trial(g: h5py.Group, tid: str, path, num_taxels: int) -> Trial:
    with _guard(path, tid):
        attrs = {k: _attr(v) for k, v in g.attrs.items()}
        if not attrs.get("complete", False):
            raise DemoFormatError(path, "incomplete (no attribute complete=True)", tid)
        shapes = {n: g[n].shape for n in g if isinstance(g[n], h5py.Dataset)}
        check_trial(path, tid, shapes, num_taxels)
        arrays = {n: g[n][()] for n in ARRAYS}
    check_trial(path, tid, shapes, num_taxels, arrays)
    return Trial(tid, **arrays, attrs=attrs)


class Demos:
    """A validated demonstration file: ``header``, ``ids`` and the trials (``demos[id]``,
    ``demos[i]``, iteration). Trials are read on access unless loaded with ``load_demos``."""

    def __init__(self, path, header: Header, ids: List[str], trials: Optional[Dict[str, Trial]] = None):
        self.path, self.header, self.ids = Path(path), header, ids
        self._trials = trials or {}

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, key) -> Trial:
        tid = self.ids[key] if isinstance(key, int) else key
        if tid in self._trials:
            return self._trials[tid]
        if tid not in self.ids:
            raise DemoFormatError(self.path, f"no trial {tid!r}; trials: {', '.join(self.ids[:10])}"
                                             f"{' ...' if len(self.ids) > 10 else ''}")
        with _open(self.path) as f:
            with _guard(self.path, tid):
                group = f["trials"][tid]
            return _read_trial(group, tid, self.path, self.header.num_taxels)

    def __iter__(self) -> Iterator[Trial]:
        return (self[tid] for tid in self.ids)


def open_demos(path, fingerprint=None) -> Demos:
    """Open and check the structure (root metadata, every complete trial's datasets and shapes);
    an incomplete trial is skipped with an :class:`IncompleteTrialWarning` naming it.

    ``fingerprint``: an expected layout fingerprint (str) or a layout with ``.fingerprint``."""
    ids = []
    with _open(path) as f:
        with _guard(path):
            header = _read_header(f, path)
            groups = _trial_groups(f, path)
        for tid, g in groups.items():
            with _guard(path, tid):
                if not g.attrs.get("complete", False):
                    warnings.warn(f"{path}: trial {tid}: incomplete (no attribute complete=True): skipped",
                                  IncompleteTrialWarning, stacklevel=2)
                    continue
                check_trial(path, tid, {n: g[n].shape for n in g}, header.num_taxels)
            ids.append(tid)
    expected = getattr(fingerprint, "fingerprint", fingerprint)
    if expected is not None and expected != header.layout_fingerprint:
        raise DemoFormatError(path, f"skin layout fingerprint {header.layout_fingerprint} "
                                    f"({header.layout_name}) does not match the expected {expected}"
                                    f"{' (' + fingerprint.name + ')' if hasattr(fingerprint, 'name') else ''}")
    return Demos(path, header, ids)


def load_demos(path, fingerprint=None) -> Demos:
    """Open, check and read every trial (NaN, time and label checks included)."""
    demos = open_demos(path, fingerprint)
    with _open(path) as f, _guard(path):
        groups = _trial_groups(f, path)
        demos._trials = {tid: _read_trial(groups[tid], tid, path, demos.header.num_taxels) for tid in demos.ids}
    return demos


def complete_ids(path) -> List[str]:
    """Ids of the complete trials in ``path`` (empty when the file does not exist; incomplete
    ones are skipped with a warning)."""
    return open_demos(path).ids if Path(path).is_file() else []


# ----------------------------------------------------------------------------- writing


def _stored(value):
    """An attribute value as HDF5 stores it: a scalar as it is, anything else as strict JSON text."""
    return value if isinstance(value, (str, int, float, bool, np.number)) else dumps(value, indent=None)


def _write_header(f: h5py.File, header: Header) -> None:
    f.attrs.update({"format": FORMAT, "format_version": FORMAT_VERSION, "rate_hz": header.rate_hz,
                    "layout_name": header.layout_name, "layout_fingerprint": header.layout_fingerprint,
                    "num_taxels": header.num_taxels, "joint_names": list(JOINT_NAMES),
                    "label_names": list(LABEL_NAMES), "finger_force_names": list(FINGER_FORCE_NAMES),
                    "object_pose_fields": list(OBJECT_POSE_FIELDS), "tactile_axes": list(TACTILE_AXES)})
    for key, value in header.attrs.items():
        f.attrs[key] = _stored(value)
    layout = f.create_group("layout")
    layout["yaml"] = header.layout_yaml
    for key, value in header.geometry.items():
        value = np.asarray(value)
        layout[key] = value.astype(h5py.string_dtype()) if value.dtype.kind in "OSU" else value
    f.create_group("trials")


def _write_trial(f: h5py.File, trial: Trial, num_taxels: int, path) -> None:
    check_trial_id(path, trial.id)
    arrays = {n: np.asarray(a, np.float32 if n == "tactile" else np.float64) for n, a in trial.arrays().items()}
    check_trial(path, trial.id, {n: a.shape for n, a in arrays.items()}, num_taxels, arrays)
    g = f.create_group(f"trials/{trial.id}")
    for name, a in arrays.items():
        options = dict(compression="gzip", compression_opts=4, shuffle=True) if a.ndim >= 2 else {}
        g.create_dataset(name, data=a, fletcher32=True, **options)  # checksum: damage is an error
    for key, value in trial.attrs.items():
        if key != "complete":
            g.attrs[key] = _stored(value)
    g.attrs["complete"] = True  # last: a trial without it was never finished


def _atomic(path: Path, fill) -> None:
    """Run ``fill(h5py.File)`` on a temp file beside ``path``, fsync, then os.replace it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            fill(f)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    try:
        fd = os.open(path.parent, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
    except OSError:
        pass


def write_demos(path, header: Header, trials: Iterable[Trial], base: Sequence = ()) -> Path:
    """Atomically write ``path`` holding the trials of the files ``base`` and then ``trials``.

    Every base file must share the header's layout fingerprint; a trial id may appear once; a
    base file's incomplete trials are left out (with the warning :func:`open_demos` gives)."""
    path = Path(path)
    bases = [Path(b) for b in base]
    complete = {}
    for b in bases:
        other = open_demos(b)
        if other.header.layout_fingerprint != header.layout_fingerprint:
            raise DemoFormatError(b, f"skin layout fingerprint {other.header.layout_fingerprint} "
                                     f"({other.header.layout_name}) differs from {header.layout_fingerprint} "
                                     f"({header.layout_name})")
        complete[b] = set(other.ids)

    def fill(f):
        _write_header(f, header)
        seen = set()
        for b in bases:
            with _open(b) as src, _guard(b):
                for tid, g in _trial_groups(src, b).items():
                    if tid not in complete[b]:
                        continue
                    if tid in seen:
                        raise DemoFormatError(b, "trial id appears twice in the merge", tid)
                    seen.add(tid)
                    obj = tid.split("/")[0]
                    dst = f["trials"].require_group(obj)
                    src.copy(g, dst, name=tid.split("/")[1])
        for trial in trials:
            if trial.id in seen:
                raise DemoFormatError(path, "trial id appears twice in the merge", trial.id)
            seen.add(trial.id)
            _write_trial(f, trial, header.num_taxels, path)

    _atomic(path, fill)
    return path


def merge_demos(path, header: Header, sources: Sequence) -> Path:
    """Atomically (re)write ``path`` with every trial of ``sources`` (e.g. itself + shards)."""
    return write_demos(path, header, (), base=sources)
