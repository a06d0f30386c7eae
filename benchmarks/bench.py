"""Issue-5 benchmark (same as ``mjx-mouse bench``): closed loop vs bare MJX vs MuJoCo C.

  python benchmarks/bench.py --batches 1 4 16 --duration 0.25            # CPU smoke
  python benchmarks/bench.py --batches 1 16 256 1024 4096 16384 --duration 0.5 \\
      --variant it2:iterations=2,ls_iterations=4 --variant-batch 4096 --memory-check   # GPU
"""

import sys

import sys as _sys  # this checkout's mjx_mouse first, not a copy installed from another
from pathlib import Path as _Path
_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))

from mjx_mouse import cli

if __name__ == "__main__":
  sys.exit(cli.main(["bench"] + sys.argv[1:]))
