"""Evaluation throughput on Ray against the local process pool, on the same machine, measured
side by side in one run.

Each executor plays the same evaluation-shaped work: ``--rounds`` calls of
:func:`agents.policy_specs.run_specs` (an evaluation makes several: the baselines' search rounds,
then the held-out episodes), each of four baselines on ``--episodes`` episodes of
``--max-steps`` decision periods, in calls of ``--chunk`` episodes. The local pool spawns its
``--workers`` processes at every call, as an evaluation does; the Ray workers stay up between
calls. The Ray cluster is the one at ``--ray-address`` (``auto``: the one on this machine,
else a fresh local Ray of ``--workers`` CPUs); its start is timed apart, as a cluster starts
once. The executors take turns (``--repeats`` times each) so that a slower stretch of a shared
machine falls on both, and their episodes must be identical.

    python benchmarks/evaluation_scaling.py [--episodes 8] [--max-steps 60] [--workers 2]

Prints episodes per second per executor and per worker (``episodes_per_s_per_worker_ray: Y``:
a cluster's reach is about Y times its CPUs), and last ``ray_over_local: X``: Ray's episodes per
second over the local pool's (the goal on one 2-core machine is >= 0.9). Part of X is the
local pool's start at every call, which Ray's lasting workers do not pay again: longer
episodes (``--max-steps``) shrink that part.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import seeds as seed_blocks  # noqa: E402
from agents.executors import Executor, LocalExecutor, RayExecutor  # noqa: E402
from agents.policy_specs import PolicySpec, run_specs  # noqa: E402

SPECS = [
    PolicySpec("run_to_failure", "run_to_failure"),
    PolicySpec("fixed_interval", "fixed_interval", 100),
    PolicySpec("rms_threshold", "rms_threshold", 2.0),
    PolicySpec("oracle", "oracle", 0.9),
]
GOAL = 0.9  # Ray's throughput over the local pool's on one machine


def play(executor: Executor, args: argparse.Namespace) -> tuple[float, list]:
    """Wall seconds of ``args.rounds`` evaluation calls on ``executor``, and their episodes."""
    seeds = seed_blocks.seeds(seed_blocks.TUNING, args.episodes)
    start = time.perf_counter()
    results = [
        run_specs(
            SPECS,
            seeds,
            {"randomize": True},
            args.max_steps,
            workers=args.workers,
            chunk=args.chunk,
            progress=False,
            executor=executor,
        )
        for _ in range(args.rounds)
    ]
    return time.perf_counter() - start, results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8, help="episodes per policy and call")
    parser.add_argument("--max-steps", type=int, default=60, help="decision periods per episode")
    parser.add_argument("--chunk", type=int, default=2, help="episodes per task")
    parser.add_argument("--rounds", type=int, default=3, help="run_specs calls per measurement")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2, help="measurements per executor")
    parser.add_argument("--ray-address", default="auto")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    cluster = RayExecutor(args.ray_address, workers=args.workers)
    started = time.perf_counter() - start
    cpus = cluster.cluster_cpus()
    local = LocalExecutor(args.workers)
    played = len(SPECS) * args.episodes * args.rounds
    times: dict[str, list[float]] = {"local": [], "ray": []}
    reference = None
    fresh = cluster.started_local
    try:
        for _ in range(args.repeats):
            for name, executor in (("local", local), ("ray", cluster)):
                wall, results = play(executor, args)
                reference = reference or results
                if results != reference:
                    raise AssertionError(f"the {name} executor played other episodes")
                times[name].append(wall)
                print(f"{name}: {played} episodes in {wall:.1f} s ({played / wall:.2f} ep/s)")
    finally:
        cluster.close()
    rate = {name: played * len(walls) / sum(walls) for name, walls in times.items()}
    print(cluster.report.summary())
    print(
        f"ray cluster: {cpus} CPUs, joined or started in {started:.1f} s"
        f"{' (a fresh local Ray)' if fresh else ''}"
    )
    print(f"identical episodes on both executors: yes ({played} per measurement)")
    print(f"episodes_per_s_local: {rate['local']:.3f}")
    print(f"episodes_per_s_ray: {rate['ray']:.3f}")
    print(f"episodes_per_s_per_worker_local: {rate['local'] / args.workers:.3f}")
    print(f"episodes_per_s_per_worker_ray: {rate['ray'] / max(cpus, 1):.3f}")
    ratio = rate["ray"] / rate["local"]
    print(f"goal ray_over_local >= {GOAL}: {'met' if ratio >= GOAL else 'missed'}")
    print(f"ray_over_local: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
