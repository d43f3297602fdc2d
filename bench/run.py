"""Run every benchmark module ``bench/bench_*.py`` (``make bench``) and print its figures.

Each module runs in a process of its own, so that no benchmark's memory, caches or threads
weigh on the next one's time or peak RSS.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).resolve().parent
    only = set(argv)
    failed = 0
    for path in sorted(here.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if only and name not in only:
            continue
        print(f"\n=== bench {name} ===", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run([sys.executable, str(path)], check=False).returncode
        if rc:  # report and go on with the other benchmarks
            failed += 1
            print(f"bench {name} FAILED: exit status {rc}", flush=True)
        print(f"(bench {name}: {time.perf_counter() - t0:.1f} s wall)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
