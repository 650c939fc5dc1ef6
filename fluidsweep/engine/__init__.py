"""One simulation: the stepper assembled from the scene's effects (`simulation`), its run directory
and time loop (`run`) and what it records (`record`).

Layers, each importing only those above it in this list: physics, dem, coupling, gas; parallel's
comm, slabs, ghosts and gas_phase; engine.simulation (Setup, schedule, the serial Simulation and
the Stepper protocol); parallel.simulation (ParallelSimulation: a Stepper composed of that Setup
and schedule, SlabParticles and the slab gas); engine.record; engine.run, which reaches the
parallel stepper through one factory (`run.stepper`).
"""

from fluidsweep.engine.run import RunResult, run, stepper
from fluidsweep.engine.simulation import (
    OVERLAP_LIMIT,
    Counts,
    RunFailed,
    Setup,
    Simulation,
    Stepper,
    choose_time_step,
    initial_state,
    is_planar,
)

__all__ = ["OVERLAP_LIMIT", "Counts", "RunFailed", "RunResult", "Setup", "Simulation", "Stepper",
           "choose_time_step", "initial_state", "is_planar", "run", "stepper"]
