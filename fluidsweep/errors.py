"""Every exception of the package, in one leaf module that imports nothing of fluidsweep.

Bad input is a `SceneError` (a ValueError): the scene, a study, a site file, a decomposition or a
report's input; the CLI exits with status 2 and the message names the key and the fix. A run that
goes wrong is a RuntimeError (`RunFailed`, the gas's, the launcher's, the cluster's): status 1.
The modules that raise them import them from here; their old homes (fluidsweep.scene,
fluidsweep.sweep.study, ...) keep the names.
"""


class SceneError(ValueError):
    """A scene that cannot be run; the message names the key and the fix."""


class StudyError(SceneError):
    """A study file (or site file) that cannot be run; the message names the key and the fix."""


class DecompositionError(SceneError):
    """The box (or the gas grid) cannot be cut into that many slabs: bad input, exit status 2."""


class ReportError(SceneError):
    """Bad input to the report (no study directory, no results table): the command exits 2."""


class MissingData(ValueError):
    """The study lacks the data of one figure; the report skips the figure and notes why."""


class RunFailed(RuntimeError):
    """The simulation became unphysical; the message names the step, the particle and the cause."""


class GasNotConverged(RuntimeError):
    """SIMPLE reached its iteration cap (raised only with SimpleControls(raise_on_failure=True))."""


class GasDiverged(RuntimeError):
    """A gas field became NaN or infinite; the state is left as it was before the step."""


class LauncherError(RuntimeError):
    """No MPI launcher matching mpi4py; the message says what to install."""


class ClusterLost(RuntimeError):
    """The cluster's workers are gone for good; raised by a client's `check()` while the study waits."""
