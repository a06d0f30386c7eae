"""Batched parameter sweeps, the public surface: a sweep config (``config.sweep_file``) run by
the engine (``mjx_mouse/engine/``) into a Zarr store written region by region, resumed, and
read back as a labelled xarray dataset. Re-exports only."""

from mjx_mouse.config.sweep_file import SweepSpec, load_config  # noqa: F401
from mjx_mouse.engine.pipeline import analysis_workers, run  # noqa: F401
from mjx_mouse.engine.plan import chunk_budget, plan  # noqa: F401
from mjx_mouse.engine.results import (attributes, export_netcdf, load, open_store,  # noqa: F401
                                      result_path, status_counts, stored_spec, summary_table)
from mjx_mouse.engine.resume import (ChunkError, check_chunk, check_output,  # noqa: F401
                                     chunks_done, stale_chunks)
from mjx_mouse.engine.store import NAME as STORE_NAME  # noqa: F401
