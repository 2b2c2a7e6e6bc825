#!/usr/bin/env python3
"""The methods table on the chain benchmark: CMC-Opt (cmc), the paper's baselines built on
cmc's LM (penalty, augl, sqp, cmopt) and IPOPT, one after the other on the same chains.

For each (L, K) it runs chain_trajectory once per solver and prints one Markdown row each: the
dimension the method searches (variables for the ambient methods, the manifold dimension for
cmc; CM-Opt's, the dimension of the equality manifold, is the variables minus the equality
rows), status, iterations, time, the final equality and inequality violations (problem units:
every constraint tolerance is 1 on the chain), the largest violation over the iterates, and
the cost.

    python3 bench/chain/methods.py --chains 5x10 --max-time 600
    python3 bench/chain/methods.py --solvers cmc,penalty --chains 2x3,5x10

--max-iter caps cmc's LM (and IPOPT); the baselines keep the reference's round and iteration
caps. Nothing else should run meanwhile.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scaling import fmt, run  # noqa: E402

import tempfile  # noqa: E402

ALL = "cmc,penalty,augl,sqp,cmopt,ipopt"


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--binary", default="build/bench/chain/chain_trajectory")
    ap.add_argument("--chains", default="5x10", help="LxK,LxK,... (default %(default)s)")
    ap.add_argument("--solvers", default=ALL, help="(default %(default)s)")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--max-time", type=float, default=600.0)
    args = ap.parse_args()
    if not os.path.exists(args.binary):
        sys.exit(f"methods.py: {args.binary} not found (build the chain_trajectory target)")
    chains = [tuple(int(v) for v in c.split("x")) for c in args.chains.split(",")]

    print("| (L, K) | solver | dimension | status | iterations | time_s | equality violation | "
          "inequality violation | max iterate violation | cost |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:
        for links, knots in chains:
            for solver in args.solvers.split(","):
                p, r = run(args.binary, links, knots, solver, 1, args.max_iter, args.max_time,
                           work)
                if r is None:
                    continue
                dim = {"cmc": p["manifold_dimension"],
                       "cmopt": p["variables"] - p["equality_rows"]}.get(solver, p["variables"])
                eq, ineq = r.get("equality_violation"), r.get("inequality_violation")
                print(f"| ({links}, {knots}) | {solver} | {dim} | {r['status']} | "
                      f"{r['iterations']} | {fmt(r['time_s'])} | {fmt(eq)} | {fmt(ineq)} | "
                      f"{fmt(r['max_iterate_violation'])} | {fmt(r['cost'], '.8g')} |",
                      flush=True)


if __name__ == "__main__":
    main()
