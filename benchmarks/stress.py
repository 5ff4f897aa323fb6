"""Random end-to-end stress run: ``sdf_fracture.fuzz`` cases through the
whole pipeline (cells, fragments, hulls, simulations, export, render), each
checked for its properties (see that module), with a table of what was
tried.

    python benchmarks/stress.py [--cases 1000] [--structures 50] [--seed 0] [--jobs 2]
    python benchmarks/stress.py --case 123      # one case, its failures in full

A case's structure comes from ``index % structures``, so a run compiles each
structure's kernels once (per job).  Writes benchmarks/results/stress.csv
(one row per case; while it runs, ``stress_partial.jsonl`` holds the cases done) and exits 1 if
any case failed.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def _work(args: tuple[list[int], int, int, object]) -> None:
    indices, structures, seed, queue = args
    import sdf_fracture as sf
    from sdf_fracture import fuzz

    sf.init("cpu")
    for i in indices:
        t = time.perf_counter()
        try:
            outcome = fuzz.run_case(fuzz.random_case(i, structures, seed))
            row = outcome.row()
        except Exception as exc:  # a case that cannot even be built is a failure too
            row = dict(index=i, status="failed", detail=f"case not built: {type(exc).__name__}: {exc}")
        row["wall_s"] = round(time.perf_counter() - t, 3)
        queue.put(row)


def _table(rows: list[dict]) -> None:
    kinds = sorted({r.get("pattern", "?") for r in rows})
    print(
        f"\n{'pattern':18s} {'cases':>6s} {'ok':>5s} {'refused':>8s} {'failed':>7s} {'fragments':>10s} {'s/case':>7s}"
    )
    for k in kinds + ["all"]:
        sel = [r for r in rows if k == "all" or r.get("pattern") == k]
        st = Counter(r["status"] for r in sel)
        frags = sum(int(r.get("fragments", 0)) for r in sel)
        secs = sum(float(r.get("wall_s", 0)) for r in sel) / max(len(sel), 1)
        print(f"{k:18s} {len(sel):6d} {st['ok']:5d} {st['refused']:8d} {st['failed']:7d} {frags:10d} {secs:7.1f}")
    flags = Counter()
    for r in rows:
        for name in ("impact", "meshes", "partial"):
            flags[name] += bool(r.get(name))
    n = max(len(rows), 1)
    print(
        f"\nwith an impact {flags['impact']} ({flags['impact'] / n:.0%}), meshed {flags['meshes']} "
        f"({flags['meshes'] / n:.0%}), partial fracture {flags['partial']}; "
        f"resolutions {dict(sorted(Counter(r.get('resolution') for r in rows).items(), key=str))}; "
        f"object nodes {min(int(r.get('nodes', 0)) for r in rows)}-{max(int(r.get('nodes', 0)) for r in rows)}"
    )
    reasons = Counter(r["detail"].split(" (")[0] for r in rows if r["status"] == "refused")
    if reasons:
        print("\nrefusals (a documented ValueError):")
        for why, count in reasons.most_common():
            print(f"  {count:4d}  {why}")
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        print("\nfailures (rerun one with --case N):")
        for r in failed:
            print(f"  case {r['index']}: {r['detail']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--start", type=int, default=0, help="first case index")
    ap.add_argument("--structures", type=int, default=None, help="distinct graph structures (default fuzz.STRUCTURES)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="processes (each compiles the structures it meets)")
    ap.add_argument("--case", type=int, default=None, help="run this one case and print its outcome")
    args = ap.parse_args()
    from sdf_fracture import fuzz

    structures = fuzz.STRUCTURES if args.structures is None else args.structures
    if args.case is not None:
        import sdf_fracture as sf

        sf.init("cpu")
        case = fuzz.random_case(args.case, structures, args.seed)
        print(case.describe())
        out = fuzz.run_case(case, determinism=True)
        print(out.status, out.reason, *out.failures, sep="\n  ")
        print({k: round(v, 3) for k, v in out.seconds.items()})
        return 0 if out.status != "failed" else 1
    indices = list(range(args.start, args.start + args.cases))
    # each job takes whole structures, so that no two compile the same one
    jobs = [[i for i in indices if (i % structures) % args.jobs == j] for j in range(args.jobs)]
    ctx = mp.get_context("spawn")
    queue = ctx.Manager().Queue()
    rows: list[dict] = []
    OUT.mkdir(exist_ok=True)
    partial = OUT / "stress_partial.jsonl"
    partial.write_text("")
    t0 = time.perf_counter()
    try:
        from tqdm import tqdm
    except ImportError:  # progress is optional
        tqdm = None
    bar = tqdm(total=len(indices), unit="case") if tqdm is not None else None
    with ctx.Pool(args.jobs) as pool:
        done = pool.map_async(_work, [(j, structures, args.seed, queue) for j in jobs if j])
        while len(rows) < len(indices):
            if done.ready() and queue.empty():
                done.get()  # a worker died: raise its error
                break
            try:
                row = queue.get(timeout=1.0)
            except Exception:  # queue.Empty from the manager
                continue
            rows.append(row)
            with partial.open("a") as fh:  # a run stopped early keeps what it did
                fh.write(json.dumps(row) + "\n")
            if row["status"] == "failed":
                (bar.write if bar is not None else print)(f"case {row['index']} failed: {row['detail']}")
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=sum(r["status"] == "failed" for r in rows))
            elif len(rows) % 25 == 0:
                print(f"{len(rows)}/{len(indices)} cases, {time.perf_counter() - t0:.0f} s", flush=True)
    if bar is not None:
        bar.close()
    rows.sort(key=lambda r: r["index"])
    print(
        f"{len(rows)} cases ({structures} structures, seed {args.seed}) in {time.perf_counter() - t0:.0f} s "
        f"on {args.jobs} processes"
    )
    _table(rows)
    write_csv(OUT / "stress.csv", rows)
    partial.unlink(missing_ok=True)
    return 1 if any(r["status"] == "failed" for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
