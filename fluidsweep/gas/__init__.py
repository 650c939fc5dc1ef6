"""The volume-averaged gas phase (PHYSICS.md 7; thesis 2.3 and 3.1): a staggered grid and one implicit
SIMPLE time step of eqs 2-27 and 2-28, with the drag of the particles as a semi-implicit source."""

from fluidsweep.gas.grid import GasState, Grid
from fluidsweep.gas.solver import (
    GasDiverged,
    GasNotConverged,
    GasProperties,
    SimpleControls,
    StepReport,
    pressure_drop,
    row_fluxes,
    step,
)

__all__ = [
    "GasDiverged",
    "GasNotConverged",
    "GasProperties",
    "GasState",
    "Grid",
    "SimpleControls",
    "StepReport",
    "pressure_drop",
    "row_fluxes",
    "step",
]
