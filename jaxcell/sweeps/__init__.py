"""Parameter sweeps: batched (vmap), looped or distributed (Dask) runs over geometry and material,
recorded case by case in a durable SQLite store, and the transit-time law fitted from them."""

from .law import TransitLawFit, fit_transit_law
from .runner import DaskExecutor, Loop, SweepSummary, Vmapped, grid, run_case_safely, run_sweep
from .store import ResultsStore, case_key
from .tasks import AbstractBatchedTask, AbstractSweepTask, IndentationSweep, TransitSweep

__all__ = [
    "AbstractBatchedTask", "AbstractSweepTask", "DaskExecutor", "IndentationSweep", "Loop", "ResultsStore",
    "SweepSummary", "TransitLawFit", "TransitSweep", "Vmapped", "case_key", "fit_transit_law", "grid",
    "run_case_safely", "run_sweep",
]
