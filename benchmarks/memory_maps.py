"""Why a long session of fits crashed inside XLA (issue 39.6), and what keeps it alive.

Every program XLA compiles for the CPU lives in memory maps of its own (code, data,
its constants) until the executable is freed, and the kernel refuses a process more
than ``vm.max_map_count`` maps (65530 by default). A session that keeps thousands of
compiled programs alive (JAX's jit caches, numpyro's, the package's) runs into that
limit, and then XLA's compiler cannot map code or start a thread: it segfaults
(``LLVM compilation error: Cannot allocate memory``, SIGSEGV) or aborts (``Check failed
... pthread_create() failed``, SIGABRT) instead of raising; jax 0.10.2 and 0.4.38 alike.

    python benchmarks/memory_maps.py reproduce   # fill the maps, then compile: SIGSEGV
    python benchmarks/memory_maps.py fits [N]    # maps held after each of N fits,
                                                 # kept, then cleared after each

``reproduce`` prints the child's last lines and its exit status; ``fits`` prints, per
fit, the maps the process holds and the growth per fit.
"""

from __future__ import annotations

import mmap
import subprocess
import sys
import time


def maps() -> int:
    """The memory maps this process holds."""
    with open("/proc/self/maps") as f:
        return sum(1 for _ in f)


def map_limit() -> int:
    with open("/proc/sys/vm/max_map_count") as f:
        return int(f.read())


def fill_and_compile(headroom: int = 2) -> None:
    """Compile one program (so that JAX, XLA and its client are loaded), hold anonymous
    maps until ``headroom`` are left, then compile another."""
    import jax
    import jax.numpy as jnp

    jax.jit(lambda x: x + 1.0)(jnp.ones(3)).block_until_ready()  # JAX and XLA loaded
    limit, held, k = map_limit(), [], 0
    now = maps()
    while now < limit - headroom:
        for _ in range(max(1, min(1000, (limit - headroom - now) // 2))):
            # alternate protections, so that the kernel cannot merge neighbours
            prot = mmap.PROT_READ if k % 2 else mmap.PROT_READ | mmap.PROT_WRITE
            held.append(mmap.mmap(-1, 4096, prot=prot))
            k += 1
        now = maps()
    print(f"holding {now} of {limit} maps; compiling", flush=True)
    print(float(jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((3, 3))).sum()), "ran", flush=True)


def reproduce() -> int:
    child = subprocess.run([sys.executable, __file__, "_fill"], capture_output=True, text=True)
    tail = (child.stdout + child.stderr).strip().splitlines()
    print("\n".join(tail[:3]))
    print(f"child exit status {child.returncode} (negative: killed by signal "
          f"{-child.returncode}; 134/-6 is SIGABRT)")
    return 0


def fits(n: int) -> int:
    import granular_hammer as gh
    from granular_hammer.data.replica import replica_experiments
    from granular_hammer.data.synthetic import simulate_dataset
    from granular_hammer.inference.fit import InferenceSettings, infer

    gh.enable_float64()
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].reset_index(drop=True)
    settings = InferenceSettings(chains=2, warmup=60, draws=60, chain_method="vectorized",
                                 progress_bar=False, hierarchical=False)
    start = maps()
    print(f"limit {map_limit()} maps; {start} at the start")
    for clear in (False, True):
        before = maps()
        for k in range(n):
            # a new data shape each fit: new programs, as a notebook exploring data makes
            data = simulate_dataset(table.iloc[: 2 + k % 4], 6.0, 15.0, n_impacts=20 + 5 * k,
                                    noise_m=2e-4, seed=k, solver="closed_form")
            t0 = time.perf_counter()
            infer(data, settings)
            if clear:
                gh.clear_caches(jax_caches=True)
            now = maps()
            print(f"{'cleared' if clear else 'kept   '} fit {k + 1}: {now} maps "
                  f"({(now - before) / (k + 1):+.0f} per fit), {time.perf_counter() - t0:.0f} s",
                  flush=True)
        gh.clear_caches(jax_caches=True)
    return 0


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "reproduce"
    if what == "_fill":
        fill_and_compile()
    elif what == "reproduce":
        sys.exit(reproduce())
    elif what == "fits":
        sys.exit(fits(int(sys.argv[2]) if len(sys.argv) > 2 else 6))
    else:
        sys.exit(f"unknown {what!r}: reproduce or fits")
