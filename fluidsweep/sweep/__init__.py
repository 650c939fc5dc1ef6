"""Studies: study files expanded into cases, run on Dask, collected into parquet tables (DESIGN.md).

`Study.from_toml(path)` reads and checks a study file; `run_study(study, out, client)` runs what is
missing in `out` and writes `out/results.parquet` and `out/timeseries.parquet`.
"""

from fluidsweep.sweep.execute import StudyReport, local_client, run_study
from fluidsweep.sweep.study import Case, Study, StudyError

__all__ = ["Case", "Study", "StudyError", "StudyReport", "local_client", "run_study"]
