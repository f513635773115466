"""Cost of the utility function (cosim.control.utility): building a LoopUtility, and per call U, dU,
dU_inv (the online algorithm calls dU_inv every update for every loop; goal ≤ 20 µs).

    python benchmarks/bench_utility.py [--repeat 5] [--calls 20000]

Prints the median over ``--repeat`` runs. OPENBLAS_NUM_THREADS defaults to 1 here: the
matrices are tiny and idle BLAS threads only slow them down on a loaded machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cosim.control.utility import LoopUtility  # noqa: E402

PLANT = ([[0.0]], [[1.0]], [[0.3413]], [[0.0]], [[1.0]])  # robot_joint
PI = ([[0.0]], [[1.0]], [[32.1]], [[8.2]])  # pi_controller


def per_call(f, args, calls: int) -> float:
    n = len(args)
    t = time.perf_counter()
    for i in range(calls):
        f(args[i % n])
    return (time.perf_counter() - t) / calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--calls", type=int, default=20000)
    a = ap.parse_args()
    builds = []
    for _ in range(a.repeat):
        t = time.perf_counter()
        u = LoopUtility(PLANT, PI)
        builds.append(time.perf_counter() - t)
    z = [float(x) for x in np.geomspace(u.z_min, u.z_max, 997)]
    kappa = [float(u.dU(x)) for x in z]
    rows = [("build LoopUtility (200 nodes)", statistics.median(builds), "s")]
    for name, f, args in (("U(z)", u.U, z), ("dU(z)", u.dU, z), ("dU_inv(kappa)", u.dU_inv, kappa),
                          ("exact(z) (Lyapunov, no spline)", u.exact, z)):
        calls = a.calls if name != "exact(z) (Lyapunov, no spline)" else max(200, a.calls // 100)
        rows.append((name, statistics.median(per_call(f, args, calls) for _ in range(a.repeat)) * 1e6, "µs"))
    zs = np.array(z)
    t = time.perf_counter()
    u.U(zs)
    rows.append((f"U(array of {len(zs)})", (time.perf_counter() - t) * 1e6 / len(zs), "µs per z"))
    for name, value, unit in rows:
        print(f"{name:34s} {value:10.3f} {unit}")


if __name__ == "__main__":
    main()
