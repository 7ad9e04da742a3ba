"""Geometric compensation: the inverse kinematics of a (calibrated) geometry."""

from __future__ import annotations

import os

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identification import GEOMETRIC_METHOD, Identification
from fourrrr.compensation.base import robot_record
from fourrrr.compensation.model_files import write_model_file
from fourrrr.io.model_file import InstrumentRecord
from fourrrr.model.description import RobotDescription
from fourrrr.model.geometry import GEOMETRY_SCHEMA, Geometry
from fourrrr.model.kinematics import inverse

#: Payload schema of the ``geometric`` kind.
GEOMETRIC_SCHEMA: dict = {
    "type": "object",
    "required": ["geometry", "mode"],
    "additionalProperties": False,
    "properties": {"geometry": GEOMETRY_SCHEMA, "mode": {"enum": [1, -1]}},
}


class GeometricCompensator:
    """Inverse kinematics of a calibrated geometry (of any robot: ``geometry.robot``), in working
    mode ``mode`` (+1: each chain in the mode its description gives; -1: every chain flipped).
    ``identification``: the identification it was fitted by (``calibrate``), None when read from a
    file or built from a geometry."""

    kind = GEOMETRIC_METHOD

    @property
    def robot(self) -> RobotDescription:
        """The robot it commands: its geometry's."""
        return self.geometry.robot

    def __init__(self, geometry: Geometry, mode: int = 1, identification: Identification | None = None):
        self.geometry = geometry
        self.mode = mode
        self.identification = identification

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return inverse(self.geometry, target_poses, mode=self.mode)

    def to_payload(self) -> dict:
        return {"geometry": self.geometry.to_dict(), "mode": self.mode}

    @classmethod
    def from_payload(cls, payload: dict) -> GeometricCompensator:
        return cls(Geometry.from_dict(payload["geometry"]), mode=int(payload.get("mode", 1)))

    def save(self, path: str | os.PathLike, instrument: InstrumentRecord | None = None) -> None:
        """Write the model file; ``instrument``: the instrument it was calibrated with (default the paper's tracker)."""
        write_model_file(
            path, self.kind, self.to_payload(), robot=robot_record(self.geometry.robot), instrument=instrument
        )
