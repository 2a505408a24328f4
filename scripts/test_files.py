"""Run each test file in a pytest process of its own, a few files at a time.

Used by ``scripts/test.sh`` (the README's test command) and ``.ci/run``, for speed:
the suite also passes in one process (``python -m pytest``; the crash inside XLA that
once stopped it was the kernel's limit on memory maps, which every fit now keeps
clear of: ``granular_hammer.caches.relieve_memory_maps``). Files run side by side
because most of a file's time is
tracing and compiling, which uses one core: on a 2-core machine (2026-12-17) the
default suite took 767 s two files at a time against 1048 s one after another (the
sampling tests use both cores, so not half). Each file's output is printed
whole when it ends, the longest files are started first, and the exit status is
non-zero when any file failed (exit 5, nothing collected, counts as passed).

    python scripts/test_files.py [--jobs N] [--marker EXPR] [FILE ...]

``--jobs`` defaults to the ``TEST_JOBS`` environment variable, else to the cores this
process may use, at most 4.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Started first (measured 2026-12-17, one core each): the files that take longest,
# so that no long file starts last and runs alone.
LONGEST_FIRST = ("test_inference.py", "test_population.py", "test_importance.py",
                 "test_law_inference.py", "test_new_law.py",
                 "test_gradients.py", "test_laws.py", "test_hierarchy.py", "test_design.py",
                 "test_compare.py", "test_phenomenology.py", "test_process_noise.py",
                 "test_sharding.py", "test_notebooks.py", "test_holdout.py", "test_model.py",
                 "test_dem.py")
NOTHING_COLLECTED = 5


def default_jobs() -> int:
    """The cores this process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def ordered(files: list[Path]) -> list[Path]:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    return sorted(files, key=lambda f: (rank.get(f.name, len(rank)), f.name))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--jobs", default=os.environ.get("TEST_JOBS", "").strip() or None)
    parser.add_argument("--marker", default="not slow", help="pytest -m expression")
    args = parser.parse_args(argv)
    try:
        jobs = default_jobs() if args.jobs is None else int(args.jobs)
    except ValueError:
        jobs = 0
    if jobs < 1:
        parser.error(f"--jobs (or TEST_JOBS) must be a positive integer, got {args.jobs!r}")
    files = args.files or sorted((ROOT / "tests").glob("test_*.py"))
    files = ordered(files)
    lock = threading.Lock()
    start = time.monotonic()

    def shown(file: Path) -> str:
        try:
            return str(file.resolve().relative_to(ROOT))
        except ValueError:
            return str(file)

    def run(file: Path) -> tuple[Path, int]:
        began = time.monotonic()
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-m", args.marker, "-p", "no:cacheprovider",
             str(file)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with lock:
            seconds = time.monotonic() - began
            print(f"== {shown(file)} (exit {proc.returncode}, {seconds:.0f} s)", flush=True)
            sys.stdout.write(proc.stdout)
            sys.stdout.flush()
        return file, proc.returncode

    print(f"running {len(files)} test files, {jobs} at a time", flush=True)
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        results = list(pool.map(run, files))
    failed = [f"{shown(file)} (exit {rc})" for file, rc in results
              if rc not in (0, NOTHING_COLLECTED)]
    elapsed = time.monotonic() - start
    if failed:
        print("FAILED: " + ", ".join(failed), flush=True)
        return 1
    print(f"all test files passed ({elapsed:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
