"""Studies: study files expanded into cases, run on Dask, collected into parquet tables (DESIGN.md).

`Study.from_toml(path)` reads and checks a study file; `run_study(study, out, client)` runs what is
missing in `out` and writes `out/results.parquet` and `out/timeseries.parquet`.
"""

from fluidsweep.errors import StudyError
from fluidsweep.sweep.execute import local_client, run_study
from fluidsweep.sweep.study import Case, Study
from fluidsweep.sweep.studyrun import StudyReport

__all__ = ["Case", "Study", "StudyError", "StudyReport", "local_client", "run_study"]
