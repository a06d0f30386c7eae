"""Between the analysis and the commands, the sweep engine: a batch of runs (``config.batch.BatchSpec``) computed on the local
devices in chunks and written region by region into a Zarr store.

``plan`` (cells, chunk size, memory budget), ``driver`` (the compiled device side: init,
rollout segments, fetch, the streaming of strides out of the recorder's ring), ``pipeline``
(the dispatcher thread, the host analysis workers, the writing of each chunk), ``resume``
(chunk markers with checksums, the output's layout), ``store`` (the Zarr layout), ``results``
(reading results back), ``provenance`` (what a result records of where it was computed).
Imports the core, the config layer and the analysis, never the commands.
"""
