"""fourrrr: calibration testbed for planar n-RRR parallel positioners (the paper's 4RRR and any other)."""

from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError

__all__ = [
    "ENVS",
    "ENV_ENTRY_POINT",
    "ENV_ID",
    "Geometry",
    "PLANAR_ENV_ENTRY_POINT",
    "PLANAR_ENV_ID",
    "WorkspaceError",
    "register_env",
]
__version__ = "0.1.0"

# The Gymnasium envs live above the library (envs/fourrrr_env) and the library never imports them:
# they are registered by their entry-point strings, so nothing of them (nor pymunk, torch, SB3) is
# imported until gymnasium.make builds one. fourrrr_env registers with this same function.
ENV_ID = "FourRRR-v0"  # the paper's 4RRR
ENV_ENTRY_POINT = "fourrrr_env.env:FourRRREnv"
PLANAR_ENV_ID = "PlanarRRR-v0"  # any planar n-RRR (robot=)
PLANAR_ENV_ENTRY_POINT = "fourrrr_env.planar:PlanarRRREnv"
#: Every env id and its entry point.
ENVS = {ENV_ID: ENV_ENTRY_POINT, PLANAR_ENV_ID: PLANAR_ENV_ENTRY_POINT}


def register_env() -> bool:
    """Register ``FourRRR-v0`` and ``PlanarRRR-v0`` unless they already are (so re-registering never
    warns); False without gymnasium."""
    try:
        import gymnasium
    except ImportError:
        return False
    for env_id, entry_point in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)
    return True


register_env()
