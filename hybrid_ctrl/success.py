"""The success metric, defined once (the paper's Sec. V-A, made precise for primitive shapes).

At the final posture a trial succeeds when all three hold:

1. **off the desk**: the object's lowest point is above the desk top by more than
   ``DESK_CLEARANCE`` (3 mm);
2. **near the palm**: the gap between the palm's pad surface (the plane z = hand_height -
   11.1 mm, facing down) and the object's highest point is under ``MAX_PALM_DISTANCE`` (2 cm);
3. **oriented**: the object's grasp axis is within ``MAX_ORIENTATION_ERROR`` (15 deg) of its
   target direction relative to the palm (the palm is fixed in the world, so palm and world
   directions coincide), sign-insensitive:

   - cylinder: its long axis, target across the hand (world y, parallel to the palm and
     perpendicular to the fingers), as the paper's potato chip cylinder;
   - box and ellipsoid: the axis that was vertical on the desk (body z), target the palm
     normal (world z), i.e. the face that lay on the desk stays parallel to the palm;
   - sphere: no axis (error 0).

World extents along z: cylinder ``r sqrt(1 - u_z^2) + (L/2)|u_z|`` for axis u; box
``sum_i |R_zi| h_i``; ellipsoid ``sqrt(sum_i (R_zi a_i)^2)``; sphere r.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from plant.objects import ObjectSpec

DESK_CLEARANCE = 0.003  # m
MAX_PALM_DISTANCE = 0.02  # m
MAX_ORIENTATION_ERROR = 15.0  # deg
PALM_PAD_DEPTH = 0.0111  # m, palm pad surface below the hand root (palm box face)


@dataclass
class GraspOutcome:
    success: bool
    off_desk: bool
    palm_distance: float  # m, >= 0
    orientation_error_deg: float
    bottom_height: float  # m above the desk

    def as_dict(self) -> dict:
        return {"success": self.success, "off_desk": self.off_desk, "palm_distance": self.palm_distance,
                "orientation_error_deg": self.orientation_error_deg, "bottom_height": self.bottom_height}


def vertical_half_extent(spec: ObjectSpec, R_WB: np.ndarray) -> float:
    """Half the object's extent along world z in orientation R_WB (body = placed frame)."""
    row = R_WB[2]
    d = spec.dims
    if spec.shape == "sphere":
        return d[0]
    if spec.shape == "cylinder":  # placed axis is body y
        uz = abs(row[1])
        return d[0] * np.sqrt(max(0.0, 1 - uz * uz)) + d[1] / 2 * uz
    if spec.shape == "box":
        return float(np.abs(row) @ (np.array(d) / 2))
    return float(np.sqrt(((row * np.array(d)) ** 2).sum()))


def orientation_error_deg(spec: ObjectSpec, R_WB: np.ndarray) -> float:
    if spec.shape == "sphere":
        return 0.0
    if spec.shape == "cylinder":
        axis, target = R_WB[:, 1], np.array([0.0, 1.0, 0.0])
    else:
        axis, target = R_WB[:, 2], np.array([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(abs(axis @ target), 0.0, 1.0))))


def evaluate_grasp(spec: ObjectSpec, position: np.ndarray, quaternion_wxyz: np.ndarray,
                   hand_height: float) -> GraspOutcome:
    """Judge the final object pose (position, quaternion in the world) against the metric."""
    q = np.asarray(quaternion_wxyz, float)
    R = RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()
    half = vertical_half_extent(spec, R)
    bottom = float(position[2] - half)
    top = float(position[2] + half)
    palm_z = hand_height - PALM_PAD_DEPTH
    distance = max(0.0, palm_z - top)
    error = orientation_error_deg(spec, R)
    off = bottom > DESK_CLEARANCE
    return GraspOutcome(off and distance < MAX_PALM_DISTANCE and error < MAX_ORIENTATION_ERROR,
                        off, distance, error, bottom)
