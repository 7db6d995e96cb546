"""The `satcompass` command.

Each subcommand is added by one `_add_*` function and runs one `_cmd_*` function; the heavy
imports happen inside them so `satcompass azimuth` stays quick. Exit codes: 0 success, 1 runtime
failure, 2 bad input (with a one-line message on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, exit 2, like every other bad input
        raise UsageError(f"{self.prog}: {message}")


def _print_json(obj: object) -> None:
    sys.stdout.write(json.dumps(obj, separators=(", ", ": ")) + "\n")


# --------------------------------------------------------------------------------------------
# azimuth


def _add_azimuth(sub: Any) -> None:
    p = sub.add_parser(
        "azimuth",
        help="reference azimuth from a position to a geostationary satellite",
        description="Azimuth (and, for the look angle, elevation) from an observer to a "
        "geostationary slot. Latitude/longitude: decimal degrees or DD-MM-SS(.s) with an "
        "optional hemisphere letter; use --lat=-12.5 for negative values.",
    )
    p.add_argument("--lat", required=True, help="observer latitude")
    p.add_argument("--lon", required=True, help="observer longitude")
    p.add_argument("--sat-lon", required=True, help="satellite longitude (east positive)")
    p.add_argument("--alt-m", type=float, default=0.0, help="ellipsoidal height, metres")
    p.add_argument("--method", default="look", choices=["look", "geodesic", "vincenty", "sphere"])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_azimuth)


def _cmd_azimuth(args: argparse.Namespace) -> int:
    import math

    from app import geodesy

    try:
        lat = geodesy.parse_degrees(args.lat, "lat")
        lon = geodesy.parse_degrees(args.lon, "lon")
        sat_lon = geodesy.parse_degrees(args.sat_lon, "lon")
    except ValueError as e:
        raise UsageError(str(e)) from None
    if not math.isfinite(args.alt_m) or not -1000.0 <= args.alt_m <= 100_000.0:
        raise UsageError(f"--alt-m {args.alt_m!r}: out of range [-1000, 100000]")
    try:
        ref = geodesy.reference_azimuth(lat, lon, sat_lon, args.alt_m, args.method)
    except geodesy.ConvergenceError as e:
        print(f"satcompass azimuth: {e}", file=sys.stderr)
        return 1
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.json:
        _print_json(
            {
                "azimuth_deg": ref.azimuth_deg,
                "elevation_deg": ref.elevation_deg,
                "method": ref.method,
            }
        )
    else:
        line = f"azimuth {ref.azimuth_deg:.4f}°"
        if ref.elevation_deg is not None:
            line += f"  elevation {ref.elevation_deg:.4f}°"
        print(f"{line}  ({ref.method})")
    return 0


# --------------------------------------------------------------------------------------------
# serve


def _add_serve(sub: Any) -> None:
    p = sub.add_parser("serve", help="run the system: sources, engine, console and API")
    p.add_argument(
        "--simulate",
        nargs="?",
        const="demo",
        default=None,
        metavar="SCENARIO",
        help="start the built-in device simulator too (default scenario: demo)",
    )
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--db", default=None, help="SQLite file (default from config)")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.server import create_app

    application = create_app(simulate=args.simulate, config_path=args.config, db_path=args.db)
    uvicorn.run(application, host=args.host, port=args.port, log_level="info")
    return 0


# --------------------------------------------------------------------------------------------

_COMMANDS: tuple[Callable[[Any], None], ...] = (_add_azimuth, _add_serve)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="satcompass", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        rc: int = args.func(args)
    except UsageError as e:
        print(str(e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
