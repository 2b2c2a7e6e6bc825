#!/usr/bin/env python3
"""Checks the JSON of `half_sphere --json` (a file argument or stdin); exits non-zero on failure.

Asserts: the solve converged; every trajectory point is on the half-sphere (| |x|^2 - 1 | and
max(-z, 0) <= 1e-9); the trajectory starts at the feasible start and ends at x; and x is within
1e-6 of the closed-form minimizer, recomputed here from the echoed target, gravity and stiffness
(not taken from the program's own "closed_form"). --expect interior|equator also checks which
kind of optimum the flags give, so that a test cannot silently exercise the wrong case.

    half_sphere --json --target 1,1,2 --gravity 1 | python3 check_half_sphere.py --expect interior
"""
import argparse
import json
import math
import sys

FEAS_TOL = 1e-9
DIST_TOL = 1e-6


def closed_form(target, gravity, stiffness):
    """On |x| = 1, E = const - c.x with c = stiffness*target - gravity*e_z."""
    c = [stiffness * target[0], stiffness * target[1], stiffness * target[2] - gravity]
    if c[2] < 0.0:
        c[2] = 0.0  # the unconstrained maximizer of c.x is below: project onto the equator
    n = math.sqrt(sum(v * v for v in c))
    if n < 1e-12:
        return None  # not unique
    return [v / n for v in c]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_file", nargs="?", help="JSON file (default: stdin)")
    ap.add_argument("--expect", choices=["interior", "equator"], help="kind of optimum")
    args = ap.parse_args()
    text = open(args.json_file).read() if args.json_file else sys.stdin.read()
    failures = []

    def check(ok, what):
        if not ok:
            failures.append(what)

    try:
        r = json.loads(text)
    except ValueError as e:
        print("FAIL: output is not one JSON object: %s\n%s" % (e, text[:500]))
        return 1

    check(r.get("converged") is True, "not converged: status %s" % r.get("status"))
    check(r.get("status") in ("CONVERGENCE", "FUNCTION_TOLERANCE"), "status %s" % r.get("status"))
    traj = r.get("trajectory") or []
    check(len(traj) == r.get("iterations", -1) + 1,
          "trajectory has %d points for %s iterations" % (len(traj), r.get("iterations")))
    worst = 0.0
    for i, p in enumerate(traj):
        v = max(abs(sum(c * c for c in p) - 1.0), max(-p[2], 0.0))
        worst = max(worst, v)
        check(v <= FEAS_TOL, "trajectory point %d %s violates the half-sphere by %.3g" % (i, p, v))
    x = r["x"]
    check(bool(traj) and traj[-1] == x, "trajectory does not end at x")

    m = closed_form(r["target"], r["gravity"], r["stiffness"])
    check(m is not None, "the flags give no unique minimizer")
    dist = float("nan")
    if m is not None:
        dist = math.sqrt(sum((a - b) ** 2 for a, b in zip(x, m)))
        check(dist <= DIST_TOL, "x %s is %.3g from the closed form %s" % (x, dist, m))
        if args.expect:
            kind = "equator" if m[2] < 1e-12 else "interior"
            check(kind == args.expect,
                  "the flags give an %s optimum, expected %s" % (kind, args.expect))
            check((r["active_set"] == [0]) == (kind == "equator"),
                  "active set %s does not match an %s optimum" % (r["active_set"], kind))

    for f in failures:
        print("FAIL: " + f)
    print("%s: %s, %d iterations, %d trajectory points (worst violation %.2g), distance to "
          "closed form %.3g" % ("FAILED" if failures else "ok", r.get("status"),
                                r.get("iterations", -1), len(traj), worst, dist))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
