"""Benchmarks: ``make bench`` (``python -m bench``) runs every ``bench/*.py`` module that has a
``main()`` and prints what each measures.

To add one, drop a module here with::

    def main(argv: Sequence[str] | None = None) -> int:   # print figures, return 0 if all is well

It is called with ``argv=[]`` (its defaults) by the runner, or run on its own with its own
options as ``.venv/bin/python -m bench.NAME ...``. Modules whose names start with ``_`` are
helpers and are skipped. Speed is always measured against a baseline *in the same process*
(a ratio), never as an absolute threshold: machines differ.
"""
