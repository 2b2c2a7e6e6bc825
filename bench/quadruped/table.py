#!/usr/bin/env python3
"""The paper's Table I on this machine: the Vision 60 jump over the hurdle solved by CMC-Opt
(cmc), the paper's baselines built on cmc's LM (penalty, augl, sqp, cmopt) and IPOPT, one
after the other from the same per-knot feasible guess.

One Markdown row per method: the dimension it searches (the reference's variable count for
the ambient methods, the manifold dimension for cmc, the equality manifold's for CM-Opt;
cmc with the Gauss-Newton model, quadruped_jump's default; `cmc-reference` is cmc stopped by
the reference's rule, as CM-Opt and SQP are, `cmc` cmc run on to its stationarity test;
`cmc-curvature` adds a row with the constraints' curvature in the model, the library's default),
status, iterations, time, the final equality and inequality violations in SI units (largest
row) and over the tolerances (the paper's measure: 2-norms of the rows divided by their
tolerances), the largest violation over the iterates, and the cost. The last column is the
time cmc took (in the first cmc row's run) to reach, at a feasible iterate, a cost at most the
row's own (- on cmc's own rows): what a method's result is worth in cmc's time. Then the
paper's rows.

    python3 bench/quadruped/table.py --max-time 900
    python3 bench/quadruped/table.py --solvers cmc,ipopt --threads 2 --trajectory jump.csv

Each method runs alone (nothing else should run meanwhile); the JSON documents are kept in
--out (default: a temporary directory). --trajectory writes cmc's trajectory as CSV for
bench/quadruped/plot_jump.py.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ALL = "cmc-reference,cmc,penalty,augl,sqp,cmopt,ipopt"
# cmc-reference: cmc with the reference's stopping rule (--stop reference), the rule the
# baselines' LMs stop by: 100 accepted steps or a relative decrease of 1e-5.
# cmc: cmc run on to its stationarity test (the library's stopping rule).
# cmc-curvature: cmc with the constraints' curvature in its model (--curvature 1).
NAMES = {"cmc-reference": "CMC-Opt (cmc, the reference's stopping rule)",
         "cmc": "CMC-Opt (cmc, to stationarity)",
         "cmc-curvature": "CMC-Opt (cmc, constraint curvature)",
         "penalty": "Penalty", "augl": "Augmented Lagrangian",
         "sqp": "SQP", "cmopt": "CM-Opt", "ipopt": "IPOPT"}
# Table I of the paper (cmc-opt.tex): dimension, time (s), violation (tolerance-scaled), cost.
PAPER = [("Penalty", "32194", "1.2e2", "1.3e1", "2.7e5"),
         ("Augmented Lagrangian", "32194", "5.9e1", "7.7", "3.1e4"),
         ("SQP", "32194", "8.4e1", "1.0e-1", "1.3e6"),
         ("CM-Opt", "2260", "8.1e1", "4.2e-1", "7.0e5"),
         ("CMC-Opt", "2260", "6.3e2", "0", "709.78")]


def fmt(v, spec=".3g"):
    return "-" if v is None else format(v, spec)


def time_to(history, cost):
    """When cmc's recorded iterates (all feasible: quadruped_jump checks each) first reached a
    cost at most `cost`: "t s (iteration k)", or "not reached"."""
    if history is None or cost is None:
        return "-"
    for k, t, c in history:
        if c <= cost:
            return f"{t:.3g} s (iteration {k})"
    return "not reached"


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--binary", default="build/bench/quadruped/quadruped_jump")
    ap.add_argument("--solvers", default=ALL, help="(default %(default)s)")
    ap.add_argument("--threads", type=int, default=1, help="cmc's and its baselines' LM")
    ap.add_argument("--max-iter", type=int, default=1000, help="cmc's LM and IPOPT")
    ap.add_argument("--max-time", type=float, default=1800.0, help="per method, seconds")
    ap.add_argument("--out", help="directory for the JSON documents (default: temporary)")
    ap.add_argument("--trajectory", help="write cmc's trajectory here (CSV)")
    args = ap.parse_args()
    if not os.path.exists(args.binary):
        sys.exit(f"table.py: {args.binary} not found (build the quadruped_jump target)")
    unknown = [s for s in args.solvers.split(",") if s not in NAMES]
    if unknown:
        sys.exit(f"table.py: unknown solver(s) {', '.join(unknown)}; known: {', '.join(NAMES)}")

    print("| method | dimension | status | iterations | time_s | equality violation (SI) | "
          "inequality violation (SI) | equality / tol | inequality / tol | "
          "max iterate violation | cost | cmc's time to this cost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    history = None  # the first cmc row's [iteration, time_s, cost] per iterate
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or tmp
        os.makedirs(work, exist_ok=True)
        for solver in args.solvers.split(","):
            out = os.path.join(work, f"jump_{solver}.json")
            cmd = [args.binary, "--solver", solver.split("-")[0], "--threads", str(args.threads),
                   "--max-iter", str(args.max_iter), "--max-cpu-time", str(args.max_time),
                   "--json", out]
            if solver == "cmc-curvature":
                cmd += ["--curvature", "1"]
            if solver == "cmc-reference":
                cmd += ["--stop", "reference"]
            if solver == "cmc" and args.trajectory:
                cmd += ["--trajectory", args.trajectory]
            if os.path.exists(out):
                os.remove(out)  # never read an earlier run's document
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if proc.returncode == 2 or not os.path.exists(out):
                sys.stderr.write(f"table.py: {' '.join(cmd)} failed:\n{proc.stderr}")
                continue
            with open(out) as f:
                doc = json.load(f)
            p, r = doc["problem"], doc["results"][0]
            dim = (p["manifold_dimension"] if solver.startswith("cmc")
                   else p["variables"] - p["equality_rows"] if solver == "cmopt"
                   else p["variables"])
            if solver.startswith("cmc") and history is None:
                history = r.get("history")
            print(f"| {NAMES[solver]} | {dim} | {r['status']} | {r['iterations']} | "
                  f"{fmt(r['time_s'])} | {fmt(r['equality_violation'])} | "
                  f"{fmt(r['inequality_violation'])} | {fmt(r['equality_violation_scaled'])} | "
                  f"{fmt(r['inequality_violation_scaled'])} | "
                  f"{fmt(r['max_iterate_violation'])} | {fmt(r['cost'], '.6g')} | "
                  f"{'-' if solver.startswith('cmc') else time_to(history, r['cost'])} |",
                  flush=True)
    print()
    print("The paper's Table I (machine not stated; violation tolerance-scaled, 0 below 1e-8):")
    print()
    print("| method | dimension | time_s | violation / tol | cost |")
    print("|---|---|---|---|---|")
    for row in PAPER:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
