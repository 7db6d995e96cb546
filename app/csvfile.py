"""The one CSV writer of every export: the console's history (``/history/{kind}.csv``) and the
field-work tables (surveys and verifications, in the API and in the console).

RFC 4180: records end in CRLF, the header is the first record, and a field holding a comma, a
double quote, CR or LF is enclosed in double quotes with its own quotes doubled (the standard
library's ``csv`` writer with minimal quoting).

Spreadsheet safety (CSV or formula injection): a spreadsheet treats a cell that starts with
``=``, ``+``, ``-`` or ``@`` as a formula, so such a cell is written with a leading apostrophe
(shown as text) unless it is a number: ``-1.5`` stays a number. :func:`guard` is that rule;
whether a cell "is a number" is the export's to say, because each knows its values:

- the history knows the stored JSON types: a number is an int or a finite float, and a text is
  guarded even when it reads like a number (a reason ``-5`` becomes ``'-5``);
- the field-work tables write their floats in full (``repr``) and leave any text that parses as
  a number alone.

Each export also chooses how a value becomes text (``yes``/``no`` or ``True``/``False``, JSON
for a list); the writer only quotes, guards and ends the records.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Final

FORMULA_START: Final = ("=", "+", "-", "@")


def is_number_text(text: str) -> bool:
    """True when ``text`` parses as a Python float (``-1.5``, ``1e3``, ``-inf``)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def guard(text: str, *, number: bool) -> str:
    """``text`` as a cell no spreadsheet runs as a formula (see the module docstring)."""
    if text[:1] in FORMULA_START and not number:
        return "'" + text
    return text


class CsvWriter:
    """Collects RFC 4180 records; :meth:`take` hands over what was written so far (a long
    export is sent in chunks while it is being written)."""

    def __init__(self) -> None:
        self._buf = io.StringIO()
        self._writer = csv.writer(self._buf, lineterminator="\r\n")

    def row(self, cells: Iterable[str]) -> None:
        self._writer.writerow(cells)

    def take(self) -> str:
        text = self._buf.getvalue()
        self._buf.seek(0)
        self._buf.truncate()
        return text


def table(header: Sequence[str], rows: Iterable[Sequence[Any]], cell: Callable[[Any], str]) -> str:
    """A whole CSV text: the header, then every row with each value written by ``cell``."""
    w = CsvWriter()
    w.row(header)
    for row in rows:
        w.row(cell(v) for v in row)
    return w.take()
