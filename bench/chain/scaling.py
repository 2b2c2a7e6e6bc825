#!/usr/bin/env python3
"""The chain benchmark's scaling table: cmc (1 and 2 threads) and IPOPT on the same chains.

Runs chain_trajectory (bench/chain/chain_trajectory.cpp, docs/chain.md) for each (L, K), reads
its JSON and prints one Markdown table: status, iterations, time, time per iteration, the time
in linearizations, step QPs and retractions (cmc), cost and the largest violation over the
iterates; then, per chain, IPOPT's time over cmc's (total and per iteration), the 2- over
1-thread speedup of cmc's linearization + retraction, and at L = 5 the cost of a knot at each
K relative to K = 100 (time per iteration / K).

    python3 bench/chain/scaling.py --binary build/bench/chain/chain_trajectory
    python3 bench/chain/scaling.py --chains 5x10,5x100 --max-iter 3000 --max-time 600

--max-iter and --max-time bound each solve (trials, wall seconds; IPOPT: iterations and CPU
seconds), so that a large chain measures its time per iteration without being solved. The
solves run one after the other; nothing else should run on the machine meanwhile.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

DEFAULT_CHAINS = "5x10,5x100,5x1000,20x10,20x100"


def run(binary, links, knots, solver, threads, max_iter, max_time, workdir):
    out = os.path.join(workdir, f"{solver}_{links}_{knots}_{threads}.json")
    cmd = [binary, "--links", str(links), "--knots", str(knots), "--solver", solver,
           "--threads", str(threads), "--max-iter", str(max_iter),
           "--max-cpu-time", str(max_time), "--json", out]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if proc.returncode == 2 or not os.path.exists(out):
        sys.stderr.write(f"scaling.py: {' '.join(cmd)} failed:\n{proc.stderr}")
        return None, None
    with open(out) as f:
        doc = json.load(f)
    return doc["problem"], doc["results"][0]


def fmt(v, spec=".3g"):
    return "-" if v is None else format(v, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--binary", default="build/bench/chain/chain_trajectory")
    ap.add_argument("--chains", default=DEFAULT_CHAINS, help="LxK,LxK,... (default %(default)s)")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--max-time", type=float, default=600.0)
    ap.add_argument("--no-ipopt", action="store_true")
    args = ap.parse_args()
    if not os.path.exists(args.binary):
        sys.exit(f"scaling.py: {args.binary} not found (build the chain_trajectory target)")
    chains = [tuple(int(v) for v in c.split("x")) for c in args.chains.split(",")]

    rows = []
    with tempfile.TemporaryDirectory() as work:
        for links, knots in chains:
            runs = [("cmc", 1), ("cmc", 2)] + ([] if args.no_ipopt else [("ipopt", 1)])
            for solver, threads in runs:
                problem, r = run(args.binary, links, knots, solver, threads, args.max_iter,
                                 args.max_time, work)
                if r is not None:
                    rows.append((links, knots, problem, r))
                    print(f"ran {solver} (L, K) = ({links}, {knots}), {threads} thread(s): "
                          f"{r['status']}, {r['iterations']} iterations, {r['time_s']:.3g} s",
                          file=sys.stderr)

    print("| (L, K) | variables | manifold dim | solver | threads | status | iterations | "
          "time_s | s / iteration | linearize_s | step_s | retract_s | cost | "
          "max iterate violation |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for links, knots, p, r in rows:
        print(f"| ({links}, {knots}) | {p['variables']} | {p['manifold_dimension']} | "
              f"{r['solver']} | {r['threads']} | {r['status']} | {r['iterations']} | "
              f"{fmt(r['time_s'])} | {fmt(r['time_per_iteration_s'])} | "
              f"{fmt(r['linearize_time_s'])} | {fmt(r['step_time_s'])} | "
              f"{fmt(r['retract_time_s'])} | {fmt(r['cost'], '.8g')} | "
              f"{fmt(r['max_iterate_violation'])} |")

    print()
    by_chain = {}
    for links, knots, p, r in rows:
        by_chain.setdefault((links, knots), {})[(r["solver"], r["threads"])] = r
    for (links, knots), rs in by_chain.items():
        c1, c2, ip = rs.get(("cmc", 1)), rs.get(("cmc", 2)), rs.get(("ipopt", 1))
        parts = []
        if c1 and ip and c1["time_s"] and ip["time_s"]:
            parts.append(f"IPOPT time / cmc time = {ip['time_s'] / c1['time_s']:.3g}")
            if c1["time_per_iteration_s"] and ip["time_per_iteration_s"]:
                parts.append("per iteration "
                             f"{ip['time_per_iteration_s'] / c1['time_per_iteration_s']:.3g}")
            parts.append(f"cost cmc {c1['cost']:.8g} vs IPOPT {ip['cost']:.8g}")
        if c1 and c2:
            # Per trial (accepted and rejected steps), so that runs cut by the time limit at
            # different points compare too.
            def per_trial(r):
                trials = (r["iterations"] or 0) + int(r.get("rejected_steps", 0))
                lr = (r["linearize_time_s"] or 0.0) + (r["retract_time_s"] or 0.0)
                return lr / max(trials, 1)
            same = c1["iterations"] == c2["iterations"] and c1["cost"] == c2["cost"]
            if per_trial(c2) > 0:
                parts.append("2-thread speedup of linearize + retract per trial "
                             f"{per_trial(c1) / per_trial(c2):.3g} "
                             f"({'same' if same else 'different'} iterations and cost)")
        print(f"({links}, {knots}): " + "; ".join(parts))
    def time_per_trial(r):
        return r["time_s"] / max((r["iterations"] or 0) + int(r.get("rejected_steps", 0)), 1)
    base = by_chain.get((5, 100), {}).get(("cmc", 1))
    if base and base["time_s"]:
        per_knot = time_per_trial(base) / 100
        for (links, knots), rs in sorted(by_chain.items()):
            c1 = rs.get(("cmc", 1))
            if links == 5 and c1 and c1["time_s"]:
                print(f"L = 5, K = {knots}: cmc time per trial and knot "
                      f"{time_per_trial(c1) / knots / per_knot:.3g}x that at K = 100")

if __name__ == "__main__":
    main()
