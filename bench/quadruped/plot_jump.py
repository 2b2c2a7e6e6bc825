#!/usr/bin/env python3
"""Pictures of a Vision 60 jump from quadruped_jump's trajectory (--trajectory FILE.csv):
a side view with the stick figure at several knots over the hurdle (PNG), the joint torques
and contact forces over time (PNG), and an animation of the whole jump (GIF, needs Pillow).

    build/bench/quadruped/quadruped_jump --solver cmc --trajectory jump.csv
    python3 bench/quadruped/plot_jump.py jump.csv --out-dir docs/images

Writes jump_side.png, jump_forces.png and jump.gif into --out-dir (default: the current
directory); nothing else.
"""
import argparse
import csv
import math
import os
import sys

LEGS = ["fl", "fr", "rl", "rr"]
POINTS = ["hip", "thigh", "knee", "foot"]
PHASES = ["stance", "rear push", "flight", "landing"]


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"plot_jump.py: {path} has no rows")
    return [{k: float(v) for k, v in r.items()} for r in rows]


def hurdle(x):
    # The terrain of the benchmark: 0.1 (cos(2 pi (x - 0.75) / 0.3) + 1) within 0.15 of 0.75.
    return 0.1 * (math.cos(2 * math.pi * (x - 0.75) / 0.3) + 1) if abs(x - 0.75) <= 0.15 else 0.0


def draw_robot(ax, r, color, alpha=1.0, lw=1.5):
    ax.plot([r["body_front_x"], r["body_back_x"]], [r["body_front_z"], r["body_back_z"]],
            color=color, lw=3 * lw, alpha=alpha, solid_capstyle="round")
    for leg in LEGS:
        xs = [r[f"{leg}_{p}_x"] for p in POINTS]
        zs = [r[f"{leg}_{p}_z"] for p in POINTS]
        ax.plot(xs, zs, color=color, lw=lw, alpha=alpha, marker="o", ms=2)


def draw_ground(ax, x0, x1):
    n = 400
    xs = [x0 + (x1 - x0) * i / (n - 1) for i in range(n)]
    ax.fill_between(xs, [hurdle(x) for x in xs], -0.05, color="0.75", zorder=0)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trajectory")
    ap.add_argument("--out-dir", default=".")
    ap.add_argument("--every", type=int, default=7, help="knots between stick figures")
    ap.add_argument("--no-gif", action="store_true")
    args = ap.parse_args()
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        sys.exit("plot_jump.py: needs matplotlib (Debian: python3-matplotlib)")
    rows = read(args.trajectory)
    os.makedirs(args.out_dir, exist_ok=True)
    xs = [r[f"{l}_{p}_x"] for r in rows for l in LEGS for p in POINTS]
    x0, x1 = min(xs) - 0.3, max(xs) + 0.3
    cmap = plt.get_cmap("viridis")

    # Side view: stick figures every few knots, the torso's path, the hurdle.
    fig, ax = plt.subplots(figsize=(11, 3.6))
    draw_ground(ax, x0, x1)
    picked = list(range(0, len(rows), args.every))
    if picked[-1] != len(rows) - 1:
        picked.append(len(rows) - 1)
    for i in picked:
        draw_robot(ax, rows[i], cmap(i / max(len(rows) - 1, 1)), alpha=0.9)
    ax.plot([r["torso_x"] for r in rows], [r["torso_z"] for r in rows], "k--", lw=0.8,
            label="torso COM")
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(-0.05, max(r["torso_z"] for r in rows) + 0.25)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"Vision 60 jump over a 0.2 m hurdle: {len(rows)} knots, "
                 f"{rows[-1]['time']:.2f} s (colour: time)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out_dir, "jump_side.png"), dpi=130)
    plt.close(fig)

    # Joint torques and vertical contact forces over time, phases shaded.
    t = [r["time"] for r in rows]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    names = ["hip", "upper", "lower"]
    for j in range(12):
        a1.plot(t, [r[f"tau{j}"] for r in rows], lw=1,
                label=f"{names[j // 4]} {LEGS[j % 4]}", color=plt.get_cmap("tab20")(j))
    a1.set_ylabel("joint torque [N m]")
    a1.legend(ncol=6, fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.08))
    for leg in LEGS:
        a2.plot(t, [r[f"{leg}_fz"] for r in rows], lw=1.2, label=f"{leg} vertical")
        a2.plot(t, [math.hypot(r[f"{leg}_fx"], r[f"{leg}_fy"]) for r in rows], lw=0.8, ls=":",
                label=f"{leg} tangential")
    a2.set_ylabel("contact force [N]")
    a2.set_xlabel("time [s]")
    a2.legend(ncol=4, fontsize=7)
    for ax in (a1, a2):
        start = 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or rows[i]["phase"] != rows[start]["phase"]:
                ph = int(rows[start]["phase"])
                ax.axvspan(t[start], t[min(i, len(rows) - 1)], color=f"C{ph}", alpha=0.08)
                if ax is a1:
                    ax.text((t[start] + t[min(i, len(rows) - 1)]) / 2, 1.01, PHASES[ph],
                            ha="center", va="bottom", fontsize=8,
                            transform=ax.get_xaxis_transform())
                start = i
    fig.tight_layout()
    fig.savefig(os.path.join(args.out_dir, "jump_forces.png"), dpi=130)
    plt.close(fig)

    if not args.no_gif:
        try:
            from matplotlib.animation import FuncAnimation, PillowWriter
            import PIL  # noqa: F401
        except ImportError:
            sys.stderr.write("plot_jump.py: no Pillow (python3-pil); the GIF is skipped\n")
            return
        fig, ax = plt.subplots(figsize=(8, 3))
        zmax = max(r["torso_z"] for r in rows) + 0.25

        def frame(i):
            ax.clear()
            draw_ground(ax, x0, x1)
            draw_robot(ax, rows[i], "C0", lw=2)
            ax.set_aspect("equal")
            ax.set_xlim(x0, x1)
            ax.set_ylim(-0.05, zmax)
            ax.set_title(f"t = {rows[i]['time']:.3f} s ({PHASES[int(rows[i]['phase'])]})")

        anim = FuncAnimation(fig, frame, frames=len(rows))
        anim.save(os.path.join(args.out_dir, "jump.gif"), writer=PillowWriter(fps=15))
        plt.close(fig)


if __name__ == "__main__":
    main()
