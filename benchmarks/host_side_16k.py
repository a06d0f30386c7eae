"""Host side of one 16384-cell chunk of the 50 s protocol: the analysis
(analysis.cells, the sweep's code path) in 2 spawn workers, the region write into a fresh Zarr
store, the file checksums of the markers, decoding the region back, reading one cell. Input: the recorder buffers of
the 12 real 50 s cells of `experiment --config configs/paper.toml --seeds 2` rebuilt from its
store (times, e_t, y, ds exact; positions zero: the analysis time does not depend on them),
tiled to 16384 cells (so the store compresses far better than real cells would).

  python benchmarks/host_side_16k.py EXPERIMENT_DIR/sweep OUT_DIR > host16k.json
"""
import concurrent.futures, json, multiprocessing, os, platform, shutil, sys, time
import numpy as np
from mjx_mouse import sweep as S
from mjx_mouse.engine import store as ST
from mjx_mouse.analysis import cells as AC
def main():
  src = sys.argv[1]; out = sys.argv[2]
  flat = S.open_store(src).load()
  n0 = flat.sizes["cell"]; N = 16384
  tile = lambda a: np.concatenate([a] * (N // n0 + 1))[:N]
  z = np.zeros((n0, 2, 512), np.float32)
  rec = {"td_t": flat["t_touchdown"].values.astype(np.float32), "lo_t": flat["t_liftoff"].values.astype(np.float32),
         "td_x": z, "td_x_other": z, "lo_x": z, "ds": flat["ds_online"].values.astype(np.float32),
         "e_t": flat["e_t"].values.astype(np.float32), "y": flat["y"].values.astype(np.float32),
         "y_spatial": z}
  rec = {k: tile(v) for k, v in rec.items()}; rec["overflow"] = np.zeros(N, bool)
  args = lambda a, b: ({k: v[a:b] for k, v in rec.items()}, np.ones(b - a, bool), np.ones(b - a, np.int8),
                       np.full(b - a, 10.0, np.float32), np.full(b - a, 30.0, np.float32),
                       np.full(b - a, 0.01, np.float32), 50.0)
  res = {"cells": N, "host": platform.node(), "cpus": os.cpu_count(), "load_start": os.getloadavg()[0]}
  W = 2
  pool = concurrent.futures.ProcessPoolExecutor(W, mp_context=multiprocessing.get_context("spawn"))
  concurrent.futures.wait([pool.submit(AC.warm_up) for _ in range(W)])
  t = time.perf_counter()
  parts = [pool.submit(AC.timed_analyse_batch, *args(a, b)) for a, b in AC.slices(N, 4 * W)]
  done = [f.result() for f in parts]
  data = AC.merge([r for r, _ in done])
  res.update(analysis_workers=W, analysis_wall_s=time.perf_counter() - t,
             analysis_cpu_s=sum(c for _, c in done))
  res["analysis_cpu_ms_per_cell"] = 1000 * res["analysis_cpu_s"] / N
  pool.shutdown()
  shutil.rmtree(out, ignore_errors=True); os.makedirs(out)
  path = __import__("pathlib").Path(out) / ST.NAME
  coords = {"cellno": np.arange(N, dtype=float)}
  t = time.perf_counter()
  ST.create(path, n_cells=N, chunk=N, n_strides=512, metrics=AC.METRICS, stride_vars=AC.STRIDE_VARS,
            coords=coords, attrs={})
  res["create_s"] = time.perf_counter() - t
  t = time.perf_counter(); ST.write_region(path, 0, data); res["write_s"] = time.perf_counter() - t
  names = ("status",) + AC.METRICS + AC.STRIDE_VARS
  t = time.perf_counter(); cs = ST.checksums(path, names, 0, N); res["file_checksums_s"] = time.perf_counter() - t
  t = time.perf_counter()
  back = ST.read_region(path, 0, N, names)  # what checking the decoded values would cost
  res["read_region_s"] = time.perf_counter() - t
  res["read_back_equal"] = all(np.array_equal(back[k], data[k], equal_nan=True) for k in names)
  res["file_checksums_again_equal"] = ST.checksums(path, names, 0, N) == cs
  res["store_bytes"] = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
  res["raw_bytes"] = int(sum(v.nbytes for v in data.values()))
  t = time.perf_counter(); S.open_store(out).isel(cell=12345)["t_touchdown"].values; res["read_one_cell_s"] = time.perf_counter() - t
  res["load_end"] = os.getloadavg()[0]
  print(json.dumps(res, indent=1))


if __name__ == '__main__':
  main()
