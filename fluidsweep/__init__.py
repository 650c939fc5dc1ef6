"""fluidsweep: CFD-DEM of wet and dry gas-fluidised beds, and studies of them."""

__version__ = "0.1.0"

from fluidsweep import _jitcache  # noqa: E402

_jitcache.configure()  # before any kernel module is imported

from fluidsweep.engine import RunFailed, RunResult, run  # noqa: E402
from fluidsweep.scene import Scene, SceneError  # noqa: E402

__all__ = ["RunFailed", "RunResult", "Scene", "SceneError", "__version__", "run"]
