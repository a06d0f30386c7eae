"""Studies: one folder each, run from the repository root as ``python -m studies.NAME`` (or
``python -m studies.NAME.SCRIPT``). Each imports only the public API of the installed
``mjx_mouse`` (``pip install -e .``); see studies/README.md."""
