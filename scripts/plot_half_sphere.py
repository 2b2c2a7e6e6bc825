#!/usr/bin/env python3
# Regenerate docs/half_sphere.png: build/examples/half_sphere --json | python3 scripts/plot_half_sphere.py
"""Draws the trajectory of `half_sphere --json` on the upper half-sphere (the paper's Fig. 4).

Reads the JSON from a file argument or stdin and writes a PNG (default docs/half_sphere.png):
a wireframe of x^2 + y^2 + z^2 = 1, z >= 0, its equator (the boundary z = 0), the iterates
joined by great-circle arcs (every iterate is on the sphere; the arcs only guide the eye), the
start, the end point, the closed-form minimizer and the attraction target's direction.
Needs matplotlib (Debian: python3-matplotlib); no display is used.
"""
import argparse
import json
import math
import sys

try:
    import matplotlib

    matplotlib.use("Agg")  # files only: works without a display, in CI and over ssh
    import matplotlib.pyplot as plt
    import numpy as np
except ImportError as e:
    sys.exit("plot_half_sphere.py: %s (install python3-matplotlib and run it with the python3 "
             "that sees it, e.g. /usr/bin/python3)" % e)


def arc(p, q, n=40):
    """Points of the great-circle arc from p to q (both unit vectors)."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    angle = math.acos(max(-1.0, min(1.0, float(p @ q))))
    if angle < 1e-9:
        return np.array([p, q])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (np.sin((1 - t) * angle) * p + np.sin(t * angle) * q) / math.sin(angle)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_file", nargs="?", help="output of half_sphere --json (default: stdin)")
    ap.add_argument("-o", "--output", default="docs/half_sphere.png", help="PNG to write")
    args = ap.parse_args()
    r = json.load(open(args.json_file) if args.json_file else sys.stdin)
    traj = np.array(r["trajectory"], float)
    if len(traj) == 0:
        sys.exit("plot_half_sphere.py: no trajectory (status %s)" % r.get("status"))

    fig = plt.figure(figsize=(7, 6), dpi=110)
    ax = fig.add_subplot(projection="3d")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 37), np.linspace(0, np.pi / 2, 10))
    ax.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v),
                      color="0.75", linewidth=0.5)
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), 0 * t, color="tab:red", linewidth=1.5,
            label="equator: boundary z = 0")

    path = np.vstack([arc(p, q) for p, q in zip(traj[:-1], traj[1:])]) if len(traj) > 1 else traj
    ax.plot(path[:, 0], path[:, 1], path[:, 2], color="tab:blue", linewidth=2, label="path")
    ax.scatter(traj[:, 0], traj[:, 1], traj[:, 2], color="tab:blue", s=14, depthshade=False,
               label="iterates (%d)" % (len(traj) - 1))
    ax.scatter(*traj[0], color="tab:green", s=60, depthshade=False, label="start")
    ax.scatter(*traj[-1], color="black", s=60, marker="s", depthshade=False, label="end")
    if r.get("closed_form"):
        ax.scatter(*r["closed_form"], color="tab:orange", s=180, marker="*", depthshade=False,
                   label="closed-form minimizer")
    # The target is usually far away: show its direction as an arrow from the end point.
    target = np.array(r["target"], float)
    pull = target - traj[-1]
    if np.linalg.norm(pull) > 1e-12:
        d = 0.5 * pull / np.linalg.norm(pull)
        ax.quiver(*traj[-1], *d, color="tab:purple", arrow_length_ratio=0.25,
                  label="toward target (%g, %g, %g)" % tuple(target))

    ax.set_title("half_sphere: E = %g z + %g/2 |x - target|^2\n%s after %d iterations, "
                 "|x - closed form| = %.1e" % (r["gravity"], r["stiffness"], r["status"],
                                              r["iterations"], r["distance_to_closed_form"] or 0),
                 fontsize=10)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_zlim(0, 1)
    ax.set_box_aspect((2, 2, 1))
    ax.view_init(elev=22, azim=-60)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.output)
    print("wrote %s" % args.output)


if __name__ == "__main__":
    main()
