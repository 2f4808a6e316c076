"""The floating-point guarantee under hostile inputs (issue 9), as a table.

Draws cases from ``tests/hostile_cases.py`` (limits of width 1e-3 to 10, gains with
K D / B^2 from 0.05 to 11, gamma to 100, eq. 17 in 30 %, 0-4 harmonics, periods 1 ms to 1e4 s,
1-3 segments, starts within 1e-12..1e-9 of a bound or of the speed limit) and runs every case
offline (CVODES, or RK4 in 15 %), every case again on the batched integrator (4 columns), and
every 20th seed through ``OnlineCPG`` for 20,000 steps with random switches, twice: as drawn
(``online``) and redrawn until the generator accepts it, half the switches blended
(``online*``: the runs integrate instead of being refused). Counts, per path:
accepted runs, inputs refused with a one-line error, and failures (NaN/inf, a sample on or
outside a bound or at the speed limit, a located solver error, an uncaught exception).

    python benchmarks/float_guarantee.py [CASES] [--workers W] [--first SEED]

Ctrl-C stops cleanly and prints the table of the cases finished so far.
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hostile_cases import OUTCOMES, draw_case, run_batched, run_offline, run_online  # noqa: E402

ONLINE_EVERY = 20
CHUNK = 50


def run_chunk(seeds: list[int]) -> list[tuple[int, str, str, str, float]]:
    warnings.simplefilter("ignore")
    rows = []
    for seed in seeds:
        case = draw_case(seed)
        t0 = time.perf_counter()
        outcome, detail = run_offline(case)
        rows.append((seed, case.method, outcome, detail[:200], time.perf_counter() - t0))
        t0 = time.perf_counter()
        outcome, detail = run_batched(case)
        rows.append((seed, "batched", outcome, detail[:200], time.perf_counter() - t0))
        if seed % ONLINE_EVERY == 0:
            t0 = time.perf_counter()
            outcome, detail = run_online(seed)
            rows.append((seed, "online", outcome, detail[:200], time.perf_counter() - t0))
            t0 = time.perf_counter()
            outcome, detail = run_online(seed, playable=True, blends=True)
            rows.append((seed, "online*", outcome, detail[:200], time.perf_counter() - t0))
    return rows


def _ignore_interrupt() -> None:
    """Workers leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def table(counts, times, examples, failed) -> str:
    paths = ("cvodes", "rk4", "batched", "online", "online*")
    head = f"{'path':<9}" + "".join(f"{o:>14}" for o in OUTCOMES) + f"{'mean s/case':>13}"
    lines = [head, "-" * len(head)]
    for p in paths:
        n = sum(counts[p].values())
        mean = times[p] / n if n else float("nan")
        lines.append(f"{p:<9}" + "".join(f"{counts[p][o]:>14}" for o in OUTCOMES)
                     + f"{mean:>13.3f}")
    for (p, o), ex in examples.items():
        lines.append(f"{p} {o}: " + "; ".join(f"seed {s}: {d}" for s, d in ex))
        if len(failed[p, o]) > len(ex):
            lines.append(f"{p} {o}, all seeds: {sorted(failed[p, o])}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", type=int, nargs="?", default=100_000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--first", type=int, default=0)
    args = ap.parse_args()
    seeds = list(range(args.first, args.first + args.cases))
    chunks = [seeds[i:i + CHUNK] for i in range(0, len(seeds), CHUNK)]
    counts = collections.defaultdict(collections.Counter)
    times = collections.Counter()
    examples, failed = collections.defaultdict(list), collections.defaultdict(list)
    finished = set()
    done, start = 0, time.perf_counter()
    from rich.progress import Progress

    pool = ProcessPoolExecutor(args.workers, initializer=_ignore_interrupt)
    try:
        with Progress() as progress:
            task = progress.add_task("hostile cases", total=len(seeds))
            futures = {pool.submit(run_chunk, c): i for i, c in enumerate(chunks)}
            for fut in as_completed(futures):
                for seed, path, outcome, detail, sec in fut.result():
                    counts[path][outcome] += 1
                    times[path] += sec
                    if outcome not in ("ok", "refused"):
                        failed[path, outcome].append(seed)
                        if len(examples[path, outcome]) < 3:
                            examples[path, outcome].append((seed, detail))
                finished.add(futures[fut])
                size = len(chunks[futures[fut]])
                done += size
                progress.update(task, advance=size)
    except KeyboardInterrupt:
        print("interrupted: the table counts the cases finished so far")
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()                  # running chunks stop now, not 50 cases later
        pool.shutdown(wait=False, cancel_futures=True)
    else:
        pool.shutdown()
    contiguous = next((i for i in range(len(chunks)) if i not in finished), len(chunks))
    print(f"{done} cases from seed {args.first} in {time.perf_counter() - start:.0f} s on "
          f"{args.workers} workers (every seed below {args.first + contiguous * CHUNK} "
          "finished)")
    print(table(counts, times, examples, failed))


if __name__ == "__main__":
    main()
