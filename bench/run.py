"""Run every benchmark module ``bench/bench_*.py`` (``make bench``) and print its figures."""

from __future__ import annotations

import importlib.util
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
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec and spec.loader
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        try:
            mod.main()
        except Exception as exc:  # report and go on with the other benchmarks
            failed += 1
            print(f"bench {name} FAILED: {exc!r}", flush=True)
        print(f"(bench {name}: {time.perf_counter() - t0:.1f} s wall)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
