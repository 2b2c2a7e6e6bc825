#!/usr/bin/env python3
"""CPU time to compile the README's first program and each example, as a user would build them.

Each program is compiled on its own with the README's command line
(g++ -std=c++17 -O2 -I include -I /usr/include/eigen3), and the compiler's user + system CPU
time is read from the kernel (getrusage of the child). With --baseline REV each program is also
compiled as it stands at git revision REV, against REV's headers, in the same run (examples
that REV does not have are skipped), so the ratios compare code, not machines or load.

Usage (from anywhere):
  python3 bench/compile_time.py                     # first program + examples
  python3 bench/compile_time.py --baseline f9a593f~1 --repeat 3
  python3 bench/compile_time.py --cxx clang++ --flags "-std=c++17 -O2"
Nothing is written into the repository: sources and binaries go to a temporary directory.
"""

import argparse
import os
import re
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def first_program(readme_text):
    """The C++ block under '## A first program' in the README."""
    m = re.search(r"^## A first program\s*$.*?^```cpp\s*$\n(.*?)^```\s*$", readme_text,
                  re.M | re.S)
    if not m:
        sys.exit("compile_time.py: no ```cpp block under '## A first program' in README.md")
    return m.group(1)


def cpu_seconds(cmd):
    """User + system CPU of one compiler run (and its children: cc1plus, as)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit("compile_time.py: compilation failed:\n%s\n%s" % (" ".join(cmd), proc.stdout))
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def best_of(cmd, repeat):
    return min(cpu_seconds(cmd) for _ in range(repeat))


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cxx", default=os.environ.get("CXX", "g++"))
    ap.add_argument("--flags", default="-std=c++17 -O2",
                    help="compiler flags (default: the README's, -std=c++17 -O2)")
    ap.add_argument("--eigen", default="/usr/include/eigen3")
    ap.add_argument("--repeat", type=int, default=1, help="report the fastest of N runs")
    ap.add_argument("--baseline", metavar="REV",
                    help="also compile each program as it stands at git revision REV")
    ap.add_argument("--no-examples", action="store_true")
    args = ap.parse_args()

    flags = shlex.split(args.flags)
    tmp = tempfile.mkdtemp(prefix="cmc-compile-time-")
    try:
        def cpu(source, include_dir, extra=()):
            cmd = [args.cxx] + flags + ["-I", include_dir, "-I", args.eigen] + list(extra) + \
                  [source, "-o", os.path.join(tmp, "a.out")]
            return best_of(cmd, args.repeat)

        # The tree to measure, and the baseline's (a git archive of REV) beside it.
        trees = [("now", ROOT)]
        if args.baseline:
            base = os.path.join(tmp, "baseline")
            os.makedirs(base)
            archive = subprocess.run(["git", "-C", ROOT, "archive", args.baseline, "include",
                                      "README.md", "examples"],
                                     stdout=subprocess.PIPE, check=True)
            subprocess.run(["tar", "-x", "-C", base], input=archive.stdout, check=True)
            trees.append((args.baseline, base))

        # Each tree's first program, extracted from its README into the temporary directory.
        firsts = []
        for i, (_, tree) in enumerate(trees):
            firsts.append(os.path.join(tmp, "first%d.cpp" % i))
            with open(os.path.join(tree, "README.md")) as f, open(firsts[-1], "w") as out:
                out.write(first_program(f.read()))
        programs = [("README first program", None, [])]  # (label, path in a tree, flags)
        if not args.no_examples:
            have_nlopt = shutil.which("pkg-config") and subprocess.run(
                ["pkg-config", "--exists", "nlopt"]).returncode == 0
            for name in sorted(os.listdir(os.path.join(ROOT, "examples"))):
                if not name.endswith(".cpp"):
                    continue
                with open(os.path.join(ROOT, "examples", name)) as f:
                    needs_nlopt = "slsqp_projection.hpp" in f.read()
                if needs_nlopt and not have_nlopt:
                    print("  examples/%s skipped (needs NLopt)" % name)
                    continue
                programs.append(("examples/" + name, os.path.join("examples", name),
                                 ["-lnlopt"] if needs_nlopt else []))

        print("%s %s, best of %d (CPU seconds, user + system):" %
              (args.cxx, " ".join(flags), args.repeat))
        header = "  %-40s %9s" % ("program", "now")
        if args.baseline:
            header += " %12s %7s" % (args.baseline, "ratio")
        print(header)
        for label, rel, extra in programs:
            line = "  %-40s" % label
            times = []
            for i, (_, tree) in enumerate(trees):
                src = firsts[i] if rel is None else os.path.join(tree, rel)
                if not os.path.exists(src):
                    times.append(None)
                    continue
                times.append(cpu(src, os.path.join(tree, "include"), extra))
            line += " %8.2fs" % times[0]
            if args.baseline:
                if times[1] is None:
                    line += " %12s %7s" % ("absent", "")
                else:
                    line += " %11.2fs %7.2f" % (times[1], times[0] / times[1])
            print(line, flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
