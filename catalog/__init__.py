"""jamsweep's catalog: the index of stored runs, and queries on them for notebooks.

>>> import catalog
>>> cat = catalog.open_catalog("results")
>>> cat.search(protocol="phi", alpha=[0.0, 0.001]).to_dataset()

It reads the run files (``<results>/<sweep>/runs/<run_id>.nc`` and ``.error.json``) and
never runs the engine. Modules: :mod:`~catalog.records` (one file -> one record),
:mod:`~catalog.index` (the index file and its freshness rule), :mod:`~catalog.grid` (runs ->
one aligned dataset), :mod:`~catalog.catalog` (the Catalog), :mod:`~catalog.esm` (intake-esm
export), :mod:`~catalog.cli` (CLI text).
"""

from .catalog import Catalog, RunUnavailableError, open_catalog, rebuild_index
from .cli import cli_rebuild
from .esm import export_intake_esm
from .grid import GRID_DIGITS

__all__ = [
    "Catalog", "RunUnavailableError", "open_catalog", "rebuild_index", "cli_rebuild",
    "export_intake_esm", "GRID_DIGITS",
]
