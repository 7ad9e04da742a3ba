"""fourrrr: calibration testbed for the 4RRR redundant planar parallel positioner."""
from fourrrr.geometry import Geometry
from fourrrr.kinematics import WorkspaceError

__all__ = ["Geometry", "WorkspaceError"]
__version__ = "0.1.0"
