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

    python benchmarks/float_guarantee.py [CASES] [--workers W] [--first SEED] [--ledger F]
                                         [--accel]

``--accel`` draws the same distribution for the bounded-acceleration model (issue 27: a_max
log-uniform in [1e-3, 1e4] rad/s^2, starts inside the braking envelope, see
``tests/hostile_cases.py``) and counts |yddot| >= a_max as ``over_acceleration``.

Ctrl-C stops cleanly and prints the table of the cases finished so far. With ``--ledger`` every
finished chunk of 50 seeds is appended to a JSON-lines file; a later run with the same ledger
skips the chunks it holds and counts them in its table, so a count of 100,000 cases (15 to 28
hours on 2 cores: 0.54 s a case while the compile cache holds the batched shapes, about 1 s
beyond) can be done in pieces. The ledger's first line fingerprints the code that
decides the outcomes (cpgtool.core, cpgtool.engine, tests/hostile_cases.py, CasADi's version):
a ledger made by other code is refused, never mixed in.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import itertools
import json
import os
import signal
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hostile_cases import OUTCOMES, draw_case, run_batched, run_offline, run_online  # noqa: E402

from cpgtool.core.oscillator import harmonics_bucket, variant_for  # noqa: E402
from cpgtool.files.atomic_files import write_text  # noqa: E402

ONLINE_EVERY = 20
CHUNK = 50
ROOT = Path(__file__).resolve().parents[1]


def code_fingerprint() -> str:
    """sha256 over the sources that decide a case's outcome, and CasADi's version."""
    import casadi

    digest = hashlib.sha256(casadi.__version__.encode())
    files = sorted(
        [
            *(ROOT / "cpgtool" / "core").rglob("*.py"),
            *(ROOT / "cpgtool" / "engine").rglob("*.py"),
            *(ROOT / "cpgtool" / "engine").rglob("*.c"),
            ROOT / "tests" / "hostile_cases.py",
        ]
    )
    for f in files:
        digest.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()


class Ledger:
    """Finished chunks, one JSON line each, after a header line with the code fingerprint."""

    def __init__(self, path: Path, accel: bool = False, dopri5: bool = False):
        self.path, self.fingerprint = path, code_fingerprint()
        self.chunks: dict[tuple[int, int], list] = {}
        header = {
            "ledger": "float_guarantee",
            "fingerprint": self.fingerprint,
            "online_every": ONLINE_EVERY,
            **({"variant": "accel"} if accel else {}),
            **({"paths": "dopri5"} if dopri5 else {}),
        }
        if not path.exists() or path.stat().st_size == 0:
            write_text(path, json.dumps(header) + "\n")
            return
        text = path.read_text()
        lines = text.split("\n")
        if not text.endswith("\n"):  # a line cut by a kill: drop it
            lines = lines[:-1]
            write_text(path, "".join(line + "\n" for line in lines if line))
        try:
            head = json.loads(lines[0])
            for rec in (json.loads(line) for line in lines[1:] if line):
                self.chunks[int(rec["first"]), int(rec["stop"])] = list(rec["rows"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise SystemExit(f"{path}: not a float_guarantee ledger ({err!r})") from None
        if head != header:
            made_by = head.get("fingerprint", "?") if isinstance(head, dict) else "?"
            raise SystemExit(
                f"{path}: fingerprint: made by other code or settings "
                f"({str(made_by)[:12]}, this code {self.fingerprint[:12]}); "
                "use a new ledger"
            )

    def add(self, first: int, stop: int, rows: list) -> None:
        self.chunks[first, stop] = rows
        line = json.dumps({"first": first, "stop": stop, "rows": rows}) + "\n"
        with self.path.open("a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


#: (joints, harmonics, variant) whose models this process has compiled or loaded
_warm_shapes: set[tuple[int, int, str]] = set()


def run_chunk(
    seeds: list[int], accel: bool = False, dopri5: bool = False
) -> list[tuple[int, str, str, str, float]]:
    warnings.simplefilter("ignore")
    rows = []
    for seed in seeds:
        case = draw_case(seed, accel)
        if dopri5:  # the compiled Dormand-Prince engine, and RK4 on the same case for its time
            shape = (
                case.limits.n,
                harmonics_bucket(max(sg.motion.n_harmonics for sg in case.segments)),
                variant_for(case.gains.for_joints(case.limits.n)),
            )
            if shape not in _warm_shapes:  # compile (or load) its models, untimed
                run_offline(case, "dopri5")
                _warm_shapes.add(shape)
            for method, path in (("dopri5", "dopri5"), ("rk4", "rk4*")):
                t0 = time.perf_counter()
                outcome, detail = run_offline(case, method)
                rows.append((seed, path, outcome, detail[:200], time.perf_counter() - t0))
            continue
        t0 = time.perf_counter()
        outcome, detail = run_offline(case)
        rows.append((seed, case.method, outcome, detail[:200], time.perf_counter() - t0))
        t0 = time.perf_counter()
        outcome, detail = run_batched(case)
        rows.append((seed, "batched", outcome, detail[:200], time.perf_counter() - t0))
        if seed % ONLINE_EVERY == 0:
            t0 = time.perf_counter()
            outcome, detail = run_online(seed, accel=accel)
            rows.append((seed, "online", outcome, detail[:200], time.perf_counter() - t0))
            t0 = time.perf_counter()
            outcome, detail = run_online(seed, playable=True, blends=True, accel=accel)
            rows.append((seed, "online*", outcome, detail[:200], time.perf_counter() - t0))
    return rows


def _ignore_interrupt() -> None:
    """Workers leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def table(counts, times, examples, failed) -> str:
    paths = [
        p for p in ("cvodes", "rk4", "batched", "online", "online*", "dopri5", "rk4*") if counts[p]
    ]
    head = f"{'path':<9}" + "".join(f"{o:>14}" for o in OUTCOMES) + f"{'mean s/case':>13}"
    lines = [head, "-" * len(head)]
    for p in paths:
        n = sum(counts[p].values())
        mean = times[p] / n if n else float("nan")
        lines.append(
            f"{p:<9}" + "".join(f"{counts[p][o]:>14}" for o in OUTCOMES) + f"{mean:>13.3f}"
        )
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
    ap.add_argument("--ledger", type=Path, help="JSON-lines file of finished chunks (resume)")
    ap.add_argument("--accel", action="store_true", help="the bounded-acceleration model")
    ap.add_argument(
        "--dopri5",
        action="store_true",
        help="every case on the compiled Dormand-Prince engine, and on RK4 for its time",
    )
    args = ap.parse_args()
    if args.cases < 1 or args.first < 0 or args.workers < 1:
        raise SystemExit("cases and workers must be >= 1, --first >= 0")
    # chunks aligned on multiples of CHUNK, so ledgers of different ranges share them
    stop_seed = args.first + args.cases
    edges = [args.first, *range((args.first // CHUNK + 1) * CHUNK, stop_seed, CHUNK), stop_seed]
    chunks = [list(range(a, b)) for a, b in itertools.pairwise(edges)]
    ledger = Ledger(args.ledger, args.accel, args.dopri5) if args.ledger else None
    counts = collections.defaultdict(collections.Counter)
    times = collections.Counter()
    case_times: dict[tuple[int, str], float] = {}
    examples, failed = collections.defaultdict(list), collections.defaultdict(list)
    finished = set()
    done, start = 0, time.perf_counter()

    def count(rows) -> None:
        for seed, path, outcome, detail, sec in rows:
            counts[path][outcome] += 1
            times[path] += sec
            if outcome == "ok":
                case_times[seed, path] = sec
            if outcome not in ("ok", "refused"):
                failed[path, outcome].append(seed)
                if len(examples[path, outcome]) < 3:
                    examples[path, outcome].append((seed, detail))

    todo = []
    for i, c in enumerate(chunks):
        key = (c[0], c[-1] + 1)
        if ledger is not None and key in ledger.chunks:
            count(ledger.chunks[key])
            finished.add(i)
            done += len(c)
        else:
            todo.append(i)
    resumed = done
    from rich.progress import Progress

    pool = ProcessPoolExecutor(args.workers, initializer=_ignore_interrupt)
    try:
        with Progress() as progress:
            task = progress.add_task("hostile cases", total=args.cases, completed=done)
            futures = {pool.submit(run_chunk, chunks[i], args.accel, args.dopri5): i for i in todo}
            for fut in as_completed(futures):
                i = futures[fut]
                rows = fut.result()
                count(rows)
                if ledger is not None:
                    ledger.add(chunks[i][0], chunks[i][-1] + 1, rows)
                finished.add(i)
                done += len(chunks[i])
                progress.update(task, advance=len(chunks[i]))
    except KeyboardInterrupt:
        print("interrupted: the table counts the cases finished so far")
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()  # running chunks stop now, not 50 cases later
        pool.shutdown(wait=False, cancel_futures=True)
    else:
        pool.shutdown()
    contiguous = next((i for i in range(len(chunks)) if i not in finished), len(chunks))
    below = chunks[contiguous][0] if contiguous < len(chunks) else stop_seed
    print(
        f"{done} cases from seed {args.first} ({resumed} from the ledger, "
        f"{done - resumed} in {time.perf_counter() - start:.0f} s on {args.workers} workers; "
        f"every seed below {below} finished)"
    )
    if ledger is not None:
        print(f"ledger {args.ledger}: code fingerprint {ledger.fingerprint[:12]}")
    print(table(counts, times, examples, failed))
    if args.dopri5:
        ratios = sorted(
            (case_times[seed, "dopri5"] / case_times[seed, "rk4*"], seed)
            for seed, path in case_times
            if path == "dopri5" and (seed, "rk4*") in case_times
        )
        if ratios:
            over = sum(r > 10 for r, _ in ratios)
            print(
                f"dopri5 time / RK4 time on the same case ({len(ratios)} cases both ran): "
                f"median {ratios[len(ratios) // 2][0]:.3g}, largest {ratios[-1][0]:.3g} "
                f"(seed {ratios[-1][1]}), {over} cases over 10x; largest dopri5 time "
                f"{max(case_times[s, 'dopri5'] for _, s in ratios):.2f} s"
            )


if __name__ == "__main__":
    main()
