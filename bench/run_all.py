"""Every benchmark in one run: rendering, labeling, compositing, pose solvers, network inference.

    python bench/run_all.py [--only render pose ...] [--small]

Each benchmark runs in its own process (so one's memory and threads never affect another's) and prints its own
figures with their baselines measured in the same run (embree vs trimesh's fallback ray caster, batched vs
per-frame label propagation, object-region uint8 vs naive float32 compositing, PnP vs Horn, ...). The closing
table collects each benchmark's summary lines and wall time. Benchmarks are not part of the test suite.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

# name -> (script, arguments for a full run, arguments for --small)
BENCHMARKS = {
    "render": ("render.py", [], ["--frames", "5"]),
    "labeling": ("labeling.py", [], ["--frames", "500", "--repeats", "1"]),
    "composite": ("composite.py", [], ["--n", "200", "--repeats", "1", "--mem-n", "50", "200"]),
    "pose": ("pose.py", [], ["--frames", "10", "--repeat", "5"]),
    "inference": ("inference.py", [], ["--frames", "10"]),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=sorted(BENCHMARKS), help="run only these")
    ap.add_argument("--small", action="store_true", help="smaller sizes, for a quick look")
    ap.add_argument("--summary-lines", type=int, default=12, help="lines of each benchmark's output in the table")
    a = ap.parse_args(argv)
    names = a.only or list(BENCHMARKS)
    rows = []
    for name in names:
        script, full_args, small_args = BENCHMARKS[name]
        cmd = [sys.executable, str(HERE / script), *(small_args if a.small else full_args)]
        print(f"\n=== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        print(proc.stdout, end="")
        if proc.returncode != 0:
            print(proc.stderr[-4000:], file=sys.stderr)
        lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
        rows.append((name, proc.returncode, dt, lines[-a.summary_lines:]))
    print("\n" + "=" * 100 + "\nSummary (each benchmark's closing lines; baselines measured in the same run)\n")
    for name, rc, dt, lines in rows:
        status = "ok" if rc == 0 else f"FAILED (exit {rc})"
        print(f"--- {name}: {status}, {dt:.0f} s")
        for ln in lines:
            print("    " + ln)
    return 0 if all(rc == 0 for _, rc, _, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
