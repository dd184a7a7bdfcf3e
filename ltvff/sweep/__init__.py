"""Parameter sweeps: many runs of one diagram on local processes or a Dask cluster.

from ltvff.sweep import grid_axis, make_plan, run_sweep
plan = make_plan([grid_axis("blocks.ff.omega_s", [1500.0, 2000.0], "grid")])
result = run_sweep(spec, plan, "out/sweep")      # runs.csv, runs.parquet, sweep.png
result.best(3)
"""

from .compose import sweep_plan
from .executors import Dask, InProcess, Processes
from .job import SweepResult, run_sweep
from .plan import (
    GridAxis,
    RandomAxis,
    SweepPlan,
    declared_sweep,
    grid_axis,
    make_plan,
    parse_grid,
    parse_random,
    random_axis,
)

__all__ = [
    "Dask",
    "GridAxis",
    "InProcess",
    "Processes",
    "RandomAxis",
    "SweepPlan",
    "SweepResult",
    "declared_sweep",
    "grid_axis",
    "make_plan",
    "parse_grid",
    "parse_random",
    "random_axis",
    "run_sweep",
    "sweep_plan",
]
