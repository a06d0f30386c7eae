"""Layer 2, run specification: parameter files, TOML validation, the one table of bounds, and
the resolver from a run specification to (Hindlimb, SimConfig, Params), batches of runs
(``batch``) and sweep files (``sweep_file``). Imports only the core."""
