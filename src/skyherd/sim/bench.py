"""The cost of one full control step, for teams from 25 to a million robots.

A step is everything a real loop does: the aerial robot's abstraction of all reference points, its
controller and broadcast (encoded and decoded), every robot's law and motor mapping, and the world's
integration. Memory is what numpy allocates for the team's state and one step's temporaries, measured
with tracemalloc.
"""

from __future__ import annotations

import gc
import time
import tracemalloc
from typing import Any

import numpy as np

from skyherd.sim.scenario import load_scenario
from skyherd.sim.simulator import Simulation

DEFAULT_SIZES = (25, 1_000, 10_000, 100_000, 1_000_000)


def bench_step(n: int, min_time: float = 1.0, min_steps: int = 5) -> dict[str, Any]:
    """Median wall time of ``Simulation.step(record=False)`` for n robots on the sinusoid scenario."""
    sc = load_scenario("sinusoid").with_overrides(robots=n, duration=1e6)
    gc.collect()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    sim = Simulation(sc)
    state = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.reset_peak()
    sim.step(record=False)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    times: list[float] = []
    t_end = time.perf_counter() + min_time
    while len(times) < min_steps or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        sim.step(record=False)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {
        "N": n,
        "steps": len(times),
        "step_s": med,
        "step_min_s": float(np.min(times)),
        "ns_per_robot_step": med / n * 1e9,
        "state_bytes": int(state),
        "peak_bytes": int(peak),
        "peak_bytes_per_robot": peak / n,
    }


def run_bench(sizes: tuple[int, ...] = DEFAULT_SIZES, min_time: float = 1.0,
              progress: Any = None) -> list[dict[str, Any]]:
    out = []
    for n in sizes:
        out.append(bench_step(n, min_time=min_time))
        if progress is not None:
            progress(1)
    return out
