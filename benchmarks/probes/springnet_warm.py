"""Newton iterations of the safety layer's spring-net solve from the design geometry and from a warm start.

    python benchmarks/probes/springnet_warm.py

superball-v1, 32 random motor-position vectors in the motor box: the solve from the design geometry; from
their equilibria after every motor moves up to 2 cm (one control period of travel); from their equilibria
for 32 other random vectors (a far start). Prints iterations (the batch's slowest), converged count, time.
"""

from __future__ import annotations

import time

import numpy as np

from superball.control.safety import SafetyModel
from superball.model import get_robot


def main() -> None:
    m = SafetyModel(get_robot("superball-v1"))
    rng = np.random.default_rng(0)
    mp = rng.uniform(m.lo, m.hi, (32, m.n_motors))
    cases = {"near (2 cm)": np.clip(mp + rng.uniform(-0.02, 0.02, mp.shape), m.lo, m.hi),
             "far (another vector)": rng.uniform(m.lo, m.hi, mp.shape)}  # fmt: skip
    t0 = time.perf_counter()
    cold = m.net.equilibrium(m.net.rest_lengths(mp))
    print(f"design start         {cold.iterations:3d} iterations, {cold.converged.sum()}/32 converged, "
          f"{(time.perf_counter() - t0) * 1e3:.0f} ms")  # fmt: skip
    for name, q in cases.items():
        for start, X0 in (("design", None), ("warm", cold.nodes)):
            t0 = time.perf_counter()
            eq = m.net.equilibrium(m.net.rest_lengths(q), X0)
            print(f"{name:20s} {start:6s} {eq.iterations:3d} iterations, {eq.converged.sum()}/32 converged, "
                  f"{(time.perf_counter() - t0) * 1e3:.0f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
