"""fourrrr: calibration testbed for planar n-RRR parallel positioners (the paper's 4RRR and any other)."""

from fourrrr.model.description import RobotDescription, load_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError

__all__ = ["ENV_PLUGIN_GROUP", "Geometry", "RobotDescription", "WorkspaceError", "load_robot", "register_env"]
__version__ = "0.1.0"

#: The entry-point group of the Gymnasium envs built on this library (``fourrrr_env`` names its
#: registration there in ``pyproject.toml``): the library never imports the envs, nor names them.
ENV_PLUGIN_GROUP = "fourrrr.envs"


def register_env() -> bool:
    """Register the envs of every :data:`ENV_PLUGIN_GROUP` entry point with Gymnasium (``FourRRR-v0``
    and ``PlanarRRR-v0`` from ``fourrrr_env``), once and cheaply: each registers its ids by
    entry-point strings, so no env module (nor pymunk, torch, SB3) is imported until
    ``gymnasium.make`` builds one. False without gymnasium."""
    from fourrrr.io.distribution import entry_points

    try:
        import gymnasium  # noqa: F401
    except ImportError:
        return False
    for ep in entry_points(ENV_PLUGIN_GROUP):
        ep.load()()
    return True


register_env()
