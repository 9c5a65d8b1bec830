"""
Run every benchmark under bench/ (``make bench``), one process each, and say how long each took.

Each script prints its own figures and writes bench/results/<name>.json (and .md/.png
where it has tables or plots). ``python -m bench.run_all NAME ...`` (from the
repository's root) runs a subset.
"""
import os
import subprocess
import sys
import time

from bench import _common  # noqa: F401  (loopback-only DDS for every child process too)

BENCHES = [
    ("synthesis", "bench_synthesis.py"),   # lbfgs vs the paper's method (speed, rollouts)
    ("reproduction", "reproduce_paper.py"),  # Sec. IV table and Fig. 3
    ("tracking", "bench_tracking.py"),     # Kanayama, J*, trajectory suite
    ("global", "bench_global.py"),         # default synthesis against a 512-start search
    ("robust", "bench_robust.py"),         # ensemble K against nominal K on imperfect robots
    ("tradeoff", "bench_tradeoff.py"),     # price of robustness against robustness (robust.json)
    ("scale", "bench_scale.py"),           # cost against N
    ("dds", "bench_dds.py"),               # lockstep over DDS, latency
    ("load", "bench_load.py"),             # 60 s of odometry at 500 Hz
    ("realtime", "bench_realtime.py"),     # 10 real-time robot pairs: timing margin, keep-alive
    ("hostile", "bench_hostile.py"),       # Paths, a cmd_vel flood, 50 synthesize calls, params
    ("universal", "bench_universal.py"),   # the shipped K of each profile on held-out paths
    ("fleet", "bench_fleet.py"),           # 1 to 50 robots: layouts, discovery, timing
]


def main(argv=None):
    wanted = set(argv if argv is not None else sys.argv[1:])
    here = os.path.dirname(os.path.abspath(__file__))
    failed = []
    for name, script in BENCHES:
        if wanted and name not in wanted:
            continue
        path = os.path.join(here, script)
        if not os.path.exists(path):
            print(f"== {name}: {script} missing", flush=True)
            failed.append(name)
            continue
        print(f"== {name} ({script})", flush=True)
        t0 = time.perf_counter()
        module = "bench." + os.path.splitext(script)[0]
        rc = subprocess.call([sys.executable, "-m", module], cwd=os.path.dirname(here))
        print(f"== {name}: exit {rc}, {time.perf_counter() - t0:.1f} s\n", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print("failed:", ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
