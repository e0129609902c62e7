"""``msc sweep``: many runs of one plan on Dask distributed, with results in one parquet table.

* ``spec``         sweep.yaml (pydantic, errors with file, field and line) and dotted plan paths;
* ``design``       the runs' parameter values: grid, list, random, Latin hypercube (pure);
* ``noise``        photo noise on the extracted points (pure);
* ``prepare``      the runs' plan texts, stable run ids and the shared bundle (shapes or photos);
* ``task``         one run as a function of its inputs (the library, never the CLI);
* ``engine``       the Dask client or LocalCluster, streaming, worker loss, resume;
* ``results``      SWEEP/results.parquet, written part by part, atomically;
* ``uncertainty``  the pressure band of ``msc sweep --uncertainty``.

Importing this package loads neither Dask nor the extraction; ``engine`` imports distributed.
"""

from .design import DesignRow, design_rows
from .prepare import Prepared, prepare
from .results import read_results
from .spec import SweepError, Sweep, SweepSpec, load_sweep, parse_sweep, sweep_from_spec

__all__ = ["DesignRow", "Prepared", "Sweep", "SweepError", "SweepSpec", "design_rows", "load_sweep", "parse_sweep",
           "prepare", "read_results", "sweep_from_spec"]
