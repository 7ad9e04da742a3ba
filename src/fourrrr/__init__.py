"""fourrrr: calibration testbed for the 4RRR redundant planar parallel positioner."""
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError
import fourrrr_env  # noqa: E402,F401  registers the Gymnasium env "FourRRR-v0" (cheap; no-op without gymnasium)

__all__ = ["Geometry", "WorkspaceError"]
__version__ = "0.1.0"
