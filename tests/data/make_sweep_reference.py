"""Writes sweep_reference_alpha_seed_individuals.npz: every variable of the sweep results.zarr of
SWEEP below (4 cells: alpha x seed, 6 s at 1.5x, individuals' jitter, one chunk), computed with
the code of main at 1ceaca1 (run it from that checkout, so that ``import mjx_mouse`` finds it):

  cd /path/to/main-checkout && python /path/to/tests/data/make_sweep_reference.py OUT.npz

tests/test_long_protocols.py runs the same sweep with the current code and compares."""
import sys
import tempfile
from pathlib import Path

import numpy as np

SWEEP = """
[sweep]
name = "main_reference"
output = "{out}"
chunk_memory_mb = 1.0
[protocol]
base_speed_m_per_min = 6.0
t_split_s = 2.0
t_post_s = 4.5
duration_s = 6.0
fast_side = "right"
[individuals]
sd = 0.05
[fixed]
"cerebellum.enabled" = true
"protocol.ratio" = 1.5
[axes]
"cerebellum.alpha" = { list = [0.3, 0.6] }
seed = { list = [0, 3] }
"""

if __name__ == "__main__":
  from mjx_mouse import sweep as S
  with tempfile.TemporaryDirectory() as tmp:
    p = Path(tmp) / "s.toml"
    p.write_text(SWEEP.replace("{out}", str(Path(tmp) / "out")))
    cfg = S.load_config(p)
    assert S.plan(cfg)["n_chunks"] == 1
    flat = S.open_store(S.run(cfg, progress=False)).load()
    np.savez_compressed(sys.argv[1], **{v: flat[v].values for v in flat.data_vars})
