"""fourrrr: calibration testbed for the 4RRR redundant planar parallel positioner."""

from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError

__all__ = ["ENV_ENTRY_POINT", "ENV_ID", "Geometry", "WorkspaceError", "register_env"]
__version__ = "0.1.0"

# The Gymnasium env lives above the library (envs/fourrrr_env) and the library never imports it:
# it is registered by its entry-point string, so nothing of it (nor pymunk, torch, SB3) is imported
# until gymnasium.make builds one. fourrrr_env registers with this same function.
ENV_ID = "FourRRR-v0"
ENV_ENTRY_POINT = "fourrrr_env.env:FourRRREnv"


def register_env() -> bool:
    """Register ``FourRRR-v0`` unless it already is (so re-registering never warns); False without gymnasium."""
    try:
        import gymnasium
    except ImportError:
        return False
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENV_ENTRY_POINT)
    return True


register_env()
