"""pynmea2 1.19 does not know THS (true heading and status, NMEA 0183 v3+); teach it, so the
independent parser checks our THS checksum and fields too. Import this module for the effect."""

from __future__ import annotations

import pynmea2


class THS(pynmea2.TalkerSentence):  # type: ignore[misc]  # registered by pynmea2's metaclass
    fields = (("Heading", "heading", float), ("Mode indicator", "mode"))


assert "THS" in pynmea2.TalkerSentence.sentence_types
