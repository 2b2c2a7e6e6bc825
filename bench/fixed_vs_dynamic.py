#!/usr/bin/env python3
"""Compare the fixed-size and Dynamic-size variants of the cmc kernel benchmarks.

Runs `kernels_benchmark --benchmark_format=json` and prints, for every benchmark pair whose
names differ only in the word `fixed` / `dynamic` (e.g. BM_tangent_space/half_sphere/fixed and
BM_tangent_space/half_sphere/dynamic), the two times and the ratio dynamic / fixed.

    python3 bench/fixed_vs_dynamic.py build/bench/kernels_benchmark --benchmark_repetitions=3
    python3 bench/fixed_vs_dynamic.py build/bench/kernels_benchmark --min-ratio 3 \
        --benchmark_filter=tangent

Every argument that this script does not know (anything starting with --benchmark_, or
everything after `--`) goes to the benchmark binary. With repetitions the median is used.
With --runs K the binary runs K times and each benchmark keeps its fastest run.

Exit status: 0 on success, 1 when some ratio is below --min-ratio, 2 when the benchmark could
not be run, a benchmark reported an error, or a fixed/dynamic pair is incomplete.
"""

import argparse
import json
import subprocess
import sys

TIME_UNIT_NS = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}
VARIANTS = ("fixed", "dynamic")


def parse_args(argv):
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        allow_abbrev=False,
        epilog="Unknown arguments are passed to the benchmark binary.",
    )
    parser.add_argument("benchmark", help="path to the kernels_benchmark executable")
    parser.add_argument("--min-ratio", type=float, default=None,
                        help="fail (exit 1) when some dynamic/fixed ratio is below this")
    parser.add_argument("--time", choices=("cpu", "real"), default="cpu",
                        help="which time to compare (default: cpu)")
    parser.add_argument("--aggregate", choices=("median", "mean", "min"), default="median",
                        help="statistic over repetitions (default: median)")
    parser.add_argument("--runs", type=int, default=1,
                        help="run the binary this many times and keep each benchmark's "
                             "fastest run (default: 1); steadier on a shared machine, where "
                             "malloc-bound Dynamic twins swing between runs")
    args, passthrough = parser.parse_known_args(argv)
    passthrough = [a for a in passthrough if a != "--"]
    return args, passthrough


def run_benchmark(binary, extra):
    # Our --benchmark_format comes last so that it wins over one in `extra`.
    cmd = [binary] + extra + ["--benchmark_format=json"]
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, check=False)
    except OSError as e:
        sys.exit("fixed_vs_dynamic: cannot run %s: %s" % (binary, e))
    if proc.returncode != 0:
        print("fixed_vs_dynamic: %s exited with status %d" % (binary, proc.returncode),
              file=sys.stderr)
        sys.exit(2)
    try:
        return json.loads(proc.stdout.decode("utf-8"))
    except ValueError as e:
        sys.exit("fixed_vs_dynamic: benchmark output is not JSON: %s" % e)


def split_name(run_name):
    """'BM_tangent_space/half_sphere/fixed' -> ('tangent_space', 'half_sphere', 'fixed')."""
    parts = run_name.split("/")
    variant = None
    rest = []
    for p in parts:
        if p in VARIANTS and variant is None:
            variant = p
        else:
            rest.append(p)
    if variant is None or not rest:
        return None
    kernel = rest[0][3:] if rest[0].startswith("BM_") else rest[0]
    problem = "/".join(rest[1:])
    return kernel, problem, variant


def collect(report, time_key, aggregate):
    """{(kernel, problem): {variant: {'ns': t, 'counters': {...}, 'error': msg}}}, order."""
    per_run = {}  # run_name -> {"iterations": [ns...], "aggregates": {name: ns}, ...}
    order = []
    skip = {"name", "run_name", "run_type", "repetitions", "repetition_index", "threads",
            "iterations", "real_time", "cpu_time", "time_unit", "family_index",
            "per_family_instance_index", "aggregate_name", "aggregate_unit", "error_occurred",
            "error_message", "label"}
    for b in report.get("benchmarks", []):
        run_name = b.get("run_name", b["name"])
        entry = per_run.setdefault(run_name, {"samples": [], "aggregates": {}, "counters": {},
                                              "error": None})
        if run_name not in order:
            order.append(run_name)
        if b.get("error_occurred"):
            entry["error"] = b.get("error_message", "error")
            continue
        if time_key not in b:
            continue
        ns = b[time_key] * TIME_UNIT_NS.get(b.get("time_unit", "ns"), 1.0)
        if b.get("run_type") == "aggregate":
            # Only time aggregates (not e.g. the coefficient of variation, which is a ratio).
            if b.get("aggregate_unit", "time") == "time":
                entry["aggregates"][b.get("aggregate_name")] = ns
        else:
            entry["samples"].append(ns)
            for k, v in b.items():
                if k not in skip and isinstance(v, (int, float)):
                    entry["counters"][k] = v

    table = {}
    keys = []
    for run_name in order:
        parsed = split_name(run_name)
        if parsed is None:
            continue
        kernel, problem, variant = parsed
        e = per_run[run_name]
        samples = sorted(e["samples"])
        if aggregate in e["aggregates"]:
            ns = e["aggregates"][aggregate]
        elif samples and aggregate == "min":
            ns = samples[0]
        elif samples and aggregate == "mean":
            ns = sum(samples) / len(samples)
        elif samples:
            mid = len(samples) // 2
            ns = samples[mid] if len(samples) % 2 else 0.5 * (samples[mid - 1] + samples[mid])
        else:
            ns = None
        key = (kernel, problem)
        if key not in table:
            table[key] = {}
            keys.append(key)
        table[key][variant] = {"ns": ns, "counters": e["counters"], "error": e["error"]}
    return table, keys


def differing_counters(fixed, dynamic):
    """Counters (iterations, active set sizes, ...) on which the twins disagree: they should
    do the same work, so a difference means the comparison is not like for like."""
    if not fixed or not dynamic:
        return []
    a, b = fixed["counters"], dynamic["counters"]
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if x is None or y is None or abs(x - y) > 1e-9 * max(1.0, abs(x), abs(y)):
            out.append(k)
    return out


def fmt_ns(ns):
    return "-" if ns is None else ("%.1f" % ns if ns < 1e5 else "%.0f" % ns)


def main(argv):
    args, extra = parse_args(argv)
    if args.runs < 1:
        sys.exit("fixed_vs_dynamic: --runs must be at least 1")
    table, keys = None, None
    for _ in range(args.runs):
        report = run_benchmark(args.benchmark, extra)
        t, k = collect(report, args.time + "_time", args.aggregate)
        if table is None:
            table, keys = t, k
            continue
        for key, pair in t.items():
            if key not in keys:
                keys.append(key)
            for variant, v in pair.items():
                old = table.setdefault(key, {}).get(variant)
                faster = old is None or (v["ns"] is not None and
                                         (old["ns"] is None or v["ns"] < old["ns"]))
                best = dict(v if faster else old)
                best["error"] = (old or {}).get("error") or v["error"]  # any run's error counts
                table[key][variant] = best
    if not keys:
        print("fixed_vs_dynamic: no fixed/dynamic benchmark pairs in the output", file=sys.stderr)
        return 2

    header = ("kernel", "problem", "fixed ns", "dynamic ns", "ratio dyn/fixed")
    rows = []
    status = 0
    notes = []
    for kernel, problem in keys:
        pair = table[(kernel, problem)]
        fixed, dynamic = pair.get("fixed"), pair.get("dynamic")
        f_ns = fixed["ns"] if fixed else None
        d_ns = dynamic["ns"] if dynamic else None
        for name, v in (("fixed", fixed), ("dynamic", dynamic)):
            if v is None:
                notes.append("%s/%s: no %s variant" % (kernel, problem, name))
                status = 2
            elif v["error"]:
                notes.append("%s/%s/%s: %s" % (kernel, problem, name, v["error"]))
                status = 2
        ratio = d_ns / f_ns if f_ns and d_ns is not None else None
        mark = ""
        if ratio is not None and args.min_ratio is not None and ratio < args.min_ratio:
            mark = "  < %g" % args.min_ratio
            if status == 0:
                status = 1
        diff = differing_counters(fixed, dynamic)
        if diff:
            notes.append("%s/%s: counters differ between the variants: %s"
                         % (kernel, problem, ", ".join(diff)))
        rows.append((kernel, problem, fmt_ns(f_ns), fmt_ns(d_ns),
                     ("-" if ratio is None else "%.2f" % ratio) + mark))

    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    line = "  ".join("%-*s" if i < 2 else "%*s" for i in range(len(header)))
    print(line % tuple(x for pair in zip(widths, header) for x in pair))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print(line % tuple(x for pair in zip(widths, r) for x in pair))
    ctx = report.get("context", {})
    runs = "" if args.runs == 1 else ", fastest of %d runs" % args.runs
    print("(%s time, %s over repetitions%s; %s CPUs @ %s MHz, load %s)"
          % (args.time, args.aggregate, runs, ctx.get("num_cpus", "?"), ctx.get("mhz_per_cpu", "?"),
             ", ".join("%.2f" % x for x in ctx.get("load_avg", [])) or "?"))
    for n in notes:
        print("note: " + n)
    if status == 1:
        print("FAIL: some dynamic/fixed ratio is below %g" % args.min_ratio)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
