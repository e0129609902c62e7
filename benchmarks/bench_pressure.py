"""Pressure stage cost: beta for every time sample, batched least squares, and the forward check.

Run: python benchmarks/bench_pressure.py
"""

import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_pressure_stage import chamber_per_element, paper_actuation, section  # noqa: E402

from msc.pipeline.pressure import pressure_stage  # noqa: E402


def best(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


print("paper Example 2, 8 elements, T = 10 ms")
for n_t in (1001, 10001):
    model, support, act = paper_actuation(2, n_t=n_t)
    for mode, sec in (("shared", section(chamber_per_element(0.5, 0.2, 8), forward_check=False)),
                      ("per_line x8", section(chamber_per_element(0.5, 0.2, 8, line=lambda j: f"c{j}"),
                                              mode="per_line", forward_check=False)),
                      ("bounded 0..30 MPa", section(chamber_per_element(0.5, 0.2, 8), forward_check=False,
                                                    min_pa=0.0, max_pa=3e7))):
        t = best(lambda: pressure_stage(model, support, act, sec))
        print(f"  {n_t:6d} samples, {mode:18s}: {t * 1e3:8.1f} ms  ({t / n_t * 1e6:.2f} us/sample)")
model, support, act = paper_actuation(2, n_t=101)
for dt in (1e-4, 5e-5):
    sec = section(chamber_per_element(0.5, 0.2, 8))
    t = best(lambda: pressure_stage(model, support, act, sec, forward_dt_s=dt), repeat=1)
    print(f"  forward check with the pressure alone, dt = {dt:g} s ({int(round(0.01 / dt))} steps): {t:.2f} s")
print("beta + least squares vs elements (1001 samples, shared)")
for n_el in (8, 32, 128):
    model, support, act = paper_actuation(2, n_t=1001, n_el=n_el)
    sec = section(chamber_per_element(0.5, 0.2, n_el), forward_check=False)
    t = best(lambda: pressure_stage(model, support, act, sec))
    print(f"  {n_el:4d} elements: {t * 1e3:8.1f} ms")
