"""Simulated rigs: generation vs writing cost, per trial and for the default studies.

    python benchmarks/bench_sim.py

Measures in one run the CPU time of simulating trials alone and of simulating and writing
them to MCAP, and extrapolates to the default CySkin study (2160 touches) and BioTac study
(10 objects x 3 movements x 5 trials x 3 days). CPU time, so a busy machine does not skew it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _harness import cpu_time, print_table

from tacticli.sim import simulate_biotac, simulate_cyskin
from tacticli.store import write_session


def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    cases = {
        # (sensor, generator factory, trials generated, trials in the default study)
        "cyskin": (lambda: simulate_cyskin(repeats=1, seed=0), 216, 2160),
        "biotac": (lambda: simulate_biotac(trials=1, sessions=1, seed=0), 30, 450),
    }
    rows = []
    for name, (make, n, full) in cases.items():
        _, sim_cpu = cpu_time(lambda make=make: sum(1 for _ in make()))
        _, both_cpu = cpu_time(
            lambda make=make, name=name: write_session(tmp / f"{name}.mcap", make())
        )
        write_cpu = max(both_cpu - sim_cpu, 1e-9)
        rows.append(
            {
                "rig": name,
                "trials": n,
                "simulate ms/trial": 1e3 * sim_cpu / n,
                "write ms/trial": 1e3 * write_cpu / n,
                "write/simulate": write_cpu / sim_cpu,
                "default study": full,
                "default study s (cpu)": both_cpu / n * full,
            }
        )
    print_table("simulate vs write (process CPU time)", rows)


if __name__ == "__main__":
    main()
