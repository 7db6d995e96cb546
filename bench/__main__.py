"""``python -m bench [NAME ...] [--list]``: run every benchmark module (or the named ones)."""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent


def discover() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.py") if not p.stem.startswith("_"))


def run(name: str) -> int:
    module = importlib.import_module(f"bench.{name}")
    main = getattr(module, "main", None)
    if not callable(main):
        return -1  # not a benchmark
    print(f"\n=== bench.{name} ===", flush=True)
    t0 = time.perf_counter()
    takes_argv = bool(inspect.signature(main).parameters)
    rc = main([]) if takes_argv else main()
    print(f"--- bench.{name}: {time.perf_counter() - t0:.1f} s, exit {rc or 0}", flush=True)
    return int(rc or 0)


def cli(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("names", nargs="*", help="modules to run (default: all)")
    ap.add_argument("--list", action="store_true", help="list the benchmark modules")
    args = ap.parse_args(argv)
    names = args.names or discover()
    if args.list:
        print("\n".join(names))
        return 0
    unknown = sorted(set(names) - set(discover()))
    if unknown:
        ap.error(f"no such benchmark: {', '.join(unknown)} (have: {', '.join(discover())})")
    failed = []
    for name in names:
        try:
            rc = run(name)
        except Exception:
            traceback.print_exc()
            rc = 1
        if rc > 0:
            failed.append(name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(cli())
