"""``python -m medideform.core.compile_kernels``: compile the kernels into numba's on-disk cache.

The Makefile's install step runs it, so a fresh clone's first window loads the kernels instead
of waiting for the compiler.
"""

from __future__ import annotations

from medideform.core.celestial import kernels_cached, warmup


def main() -> None:
    """Compile (or load) every kernel and say which it was and how long it took."""
    cached = kernels_cached()
    secs = warmup()
    print(
        f"medideform: kernels {'loaded from the cache' if cached else 'compiled'} in {secs:.1f} s"
    )


if __name__ == "__main__":
    main()
