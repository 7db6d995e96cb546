"""The `satcompass` command.

Each subcommand is added by one `_add_*` function and runs one `_cmd_*` function; the heavy
imports happen inside them so `satcompass azimuth` stays quick. Exit codes: 0 success, 1 runtime
failure, 2 bad input (with a one-line message on stderr).

Why one file (for now): one ``_add_X``/``_cmd_X`` pair per subcommand, each short, sharing the
parser, the JSON printer and the exit-code rules (DESIGN.md's CLI contract); a newcomer reads
the whole command line in one place. A subcommand that grows past a screen moves out.
"""

from __future__ import annotations

import argparse
import json
import os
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
    p.add_argument("--host", default=None, help="listen address (default from config: 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default from config: 8000)")
    p.add_argument("--db", default=None, help="SQLite file (default from config)")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    # The deviation fit (numpy, a few thousand rows by five columns, on the store's writer
    # thread) gains nothing from BLAS threads, and OpenBLAS's idle workers spin after every
    # call: one thread. Set before numpy is first imported; a value from the environment wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from app.config import ConfigError, load_config
    from app.server import create_app

    # Everything is checked, and the port bound, before anything is created: a bad start is
    # one line and exit 2, with no database made and no admin password printed.
    try:
        config = load_config(args.config)
    except ConfigError as e:
        raise UsageError(f"satcompass serve: {e}") from None
    if args.simulate:
        from app.sim.scenario import ScenarioError, load_scenario

        try:
            load_scenario(args.simulate)
        except (ScenarioError, OSError) as e:
            raise UsageError(f"satcompass serve: --simulate {args.simulate}: {e}") from None
    host = args.host or config.server.host
    port = args.port if args.port is not None else config.server.port
    if not 0 < port < 65536:
        raise UsageError(f"satcompass serve: --port {port}: not a TCP port")
    db_path = args.db or config.store.db
    _check_serve(config, db_path)
    limits = _serve_limits(config)  # refused now, before anything is created
    sock = _bind(host, port)
    application = create_app(
        simulate=args.simulate, config_path=args.config, db_path=db_path, config=config
    )
    _run_guarded(application, config, limits, host, port, sock, "serve")
    return 0


def _run_guarded(
    application: Any, config: Any, limits: Any, host: str, port: int, sock: Any, what: str
) -> None:
    """uvicorn on a bound socket, behind app/guard.py's limits (serve and fleet alike)."""
    import uvicorn

    from app.guard import protocol_class

    trusted = list(config.server.trusted_proxies)
    uv_config = uvicorn.Config(
        application,
        log_level="info",
        # no access log: a line per request (the console's streams, every API poll) costs the
        # server as much as a cheap request; errors and the server's own messages are logged
        access_log=False,
        http=protocol_class(limits),
        # X-Forwarded-For only from the proxies the configuration names (uvicorn's default
        # believes it from 127.0.0.1: anyone on the PC could forge their address)
        proxy_headers=bool(trusted),
        forwarded_allow_ips=trusted or None,
        timeout_keep_alive=int(limits.keep_alive_s) or 1,
        # open streams (SSE, WebSocket) are cut after this on shutdown, not waited on
        timeout_graceful_shutdown=3,
    )
    _quiet_logs()
    shown = f"[{host}]" if ":" in host else host
    print(f"satcompass {what}: starting on http://{shown}:{port}", file=sys.stderr, flush=True)
    uvicorn.Server(uv_config).run(sockets=[sock])


def _check_serve(config: Any, db_path: str) -> None:
    """What the runtime would refuse only after creating the database: refused now."""
    from app import auth, satellites
    from app.engine.core import EngineConfig

    try:
        EngineConfig.from_mapping(dict(config.engine))
    except (ValueError, TypeError) as e:
        raise UsageError(f"satcompass serve: engine: {e}") from None
    try:
        satellites.resolve(str(config.satellite.name))
    except (ValueError, KeyError, LookupError) as e:
        raise UsageError(f"satcompass serve: satellite.name: {e}") from None
    given = os.environ.get(auth.ADMIN_PASSWORD_ENV)
    if given and not os.path.exists(db_path):  # first start: the admin is made from it
        try:
            auth.check_password_policy(given)
        except ValueError as e:
            raise UsageError(f"satcompass serve: {auth.ADMIN_PASSWORD_ENV}: {e}") from None


def _serve_limits(config: Any) -> Any:
    """The guard's limits, the connection cap kept well below the descriptor limit (raised to
    the hard limit first: every connection is a descriptor, and so is every device and file)."""
    import contextlib
    import resource

    from app.guard import Limits

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != hard:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
            soft = hard
    s = config.server
    room = soft - 256  # devices, outputs, the database, the simulator, logs
    total = s.max_connections
    if soft != resource.RLIM_INFINITY and total > room // 2:
        total = max(16, room // 2)
        print(
            f"satcompass serve: server.max_connections {s.max_connections} lowered to {total} "
            f"(file descriptor limit {soft})",
            file=sys.stderr,
        )
    return Limits(
        header_timeout_s=s.header_timeout_s,
        body_timeout_s=s.body_timeout_s,
        keep_alive_s=s.keep_alive_s,
        max_header_bytes=s.max_header_bytes,
        max_headers=s.max_headers,
        max_connections=total,
        max_connections_per_address=min(s.max_connections_per_address, total),
    )


def _bind(host: str, port: int) -> Any:
    """The listening socket, bound now (a port in use or a bad host: one line, exit 2)."""
    import socket

    try:
        infos = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE | socket.AI_NUMERICSERV
        )
    except (OSError, UnicodeError) as e:
        raise UsageError(
            f"satcompass serve: --host {host}: {getattr(e, 'strerror', e) or e}"
        ) from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(addr)
        sock.set_inheritable(True)
    except OSError as e:
        sock.close()
        raise UsageError(f"satcompass serve: {host}:{port}: {e.strerror or e}") from None
    return sock


def _quiet_logs() -> None:
    import logging

    from app.guard import RedactTokens

    for name in ("uvicorn.error", "uvicorn.access", "uvicorn"):
        logging.getLogger(name).addFilter(RedactTokens())


# --------------------------------------------------------------------------------------------
# fleet (the command post's view over the broker, docs/fleet.md)


def _add_fleet(sub: Any) -> None:
    p = sub.add_parser("fleet", help="the command post's view of every vehicle, over MQTT")
    p.add_argument("--config", required=True, help="TOML configuration file with [mqtt]")
    p.add_argument("--host", default=None, help="listen address (default from config)")
    p.add_argument("--port", type=int, default=None, help="port (default from config: 8000)")
    p.add_argument("--db", default=None, help="the fleet's SQLite file (default [fleet] db)")
    p.set_defaults(func=_cmd_fleet)


def _cmd_fleet(args: argparse.Namespace) -> int:
    from app.config import ConfigError, load_config
    from app.fleet.service import create_fleet_app

    try:
        config = load_config(args.config)
    except ConfigError as e:
        raise UsageError(f"satcompass fleet: {e}") from None
    if config.mqtt is None:
        raise UsageError(f"satcompass fleet: {args.config}: needs an [mqtt] section (the broker)")
    host = args.host or config.server.host
    port = args.port if args.port is not None else config.server.port
    if not 0 < port < 65536:
        raise UsageError(f"satcompass fleet: --port {port}: not a TCP port")
    limits = _serve_limits(config)
    sock = _bind(host, port)
    application = create_fleet_app(config, db_path=args.db)
    _run_guarded(application, config, limits, host, port, sock, "fleet")
    return 0


# --------------------------------------------------------------------------------------------
# user and token (the store's people and API tokens)

_DEFAULT_DB = "var/satcompass.db"


def _db_arg(p: Any) -> None:
    p.add_argument(
        "--db", default=_DEFAULT_DB, help=f"SQLite file (default {_DEFAULT_DB}; created if missing)"
    )


def _cli_actor() -> str:
    import getpass

    try:
        return f"cli:{getpass.getuser()}"
    except (KeyError, OSError):  # no passwd entry (containers)
        return "cli"


def _read_password(what: str) -> str:
    """One line from stdin (a prompt without echo on a terminal); refuses a bad password."""
    import getpass

    from app import auth

    if sys.stdin is not None and sys.stdin.isatty():
        line = getpass.getpass(f"{what}: ")
    else:
        line = sys.stdin.readline() if sys.stdin is not None else ""
        line = line.removesuffix("\n").removesuffix("\r")
    try:
        auth.check_password_policy(line)
    except auth.PasswordPolicyError as e:
        raise UsageError(f"{what}: {e} (give it on stdin, one line)") from None
    return line


def _open_store(args: argparse.Namespace, prog: str) -> Any:
    from app.store import Store, StoreError

    try:
        return Store(args.db)
    except StoreError as e:
        raise UsageError(f"{prog}: {e}") from None


def _add_user(sub: Any) -> None:
    p = sub.add_parser("user", help="manage console users (roles viewer, operator, admin)")
    us = p.add_subparsers(dest="user_command", required=True, parser_class=_Parser)
    a = us.add_parser(
        "add",
        help="add a user",
        description="Add a user; the password is read from stdin "
        "(one line, at least 12 characters, not a common password).",
    )
    a.add_argument("name")
    a.add_argument("--role", required=True, choices=["viewer", "operator", "admin"])
    ls = us.add_parser("list", help="list users")
    ls.add_argument("--json", action="store_true", help="print one JSON array")
    pw = us.add_parser("passwd", help="set a user's password (read from stdin, one line)")
    pw.add_argument("name")
    r = us.add_parser("role", help="change a user's role")
    r.add_argument("name")
    r.add_argument("role", choices=["viewer", "operator", "admin"])
    d = us.add_parser("disable", help="disable a user (sign-in refused)")
    d.add_argument("name")
    e = us.add_parser("enable", help="enable a disabled user")
    e.add_argument("name")
    un = us.add_parser(
        "unlock",
        help="lift the sign-in throttle of a user name (a running server applies it within 1 s)",
    )
    un.add_argument("name")
    for leaf in (a, ls, pw, r, d, e, un):
        _db_arg(leaf)
    p.set_defaults(func=_cmd_user)


def _cmd_user(args: argparse.Namespace) -> int:
    import dataclasses

    from app.store import StoreError

    prog = f"satcompass user {args.user_command}"
    password = None
    if args.user_command in ("add", "passwd"):
        password = _read_password(f"password for {args.name}")
    store = _open_store(args, prog)
    by = _cli_actor()
    try:
        if args.user_command == "add":
            u = store.add_user(args.name, args.role, password, by=by)
            print(f"user {u.name} added (role {u.role})")
        elif args.user_command == "list":
            users = store.list_users()
            if args.json:
                _print_json([dataclasses.asdict(u) for u in users])
            else:
                for u in users:
                    print(f"{u.name}\t{u.role}" + ("\tdisabled" if u.disabled else ""))
        elif args.user_command == "passwd":
            u = store.set_password(args.name, password, by=by)
            print(f"password of {u.name} changed")
        elif args.user_command == "role":
            u = store.set_role(args.name, args.role, by=by)
            print(f"user {u.name} is now {u.role}")
        elif args.user_command == "disable":
            u = store.disable_user(args.name, by=by)
            print(f"user {u.name} disabled")
        elif args.user_command == "unlock":
            store.record_unlock(args.name, by=by)
            print(f"sign-in throttle of {args.name} lifted")
        else:
            u = store.enable_user(args.name, by=by)
            print(f"user {u.name} enabled")
    except StoreError as e:
        raise UsageError(f"{prog}: {e}") from None
    finally:
        store.close()
    return 0


def _add_token(sub: Any) -> None:
    p = sub.add_parser("token", help="manage API bearer tokens (scopes read, operate, admin)")
    ts = p.add_subparsers(dest="token_command", required=True, parser_class=_Parser)
    c = ts.add_parser(
        "create",
        help="create a token and print it (shown this once)",
        description="Create an API token; the token alone is the last line of stdout.",
    )
    c.add_argument("--scope", required=True, choices=["read", "operate", "admin"])
    c.add_argument("--name", default="cli", help="a label for the token (default: cli)")
    ls = ts.add_parser("list", help="list tokens (never their values)")
    ls.add_argument("--json", action="store_true", help="print one JSON array")
    r = ts.add_parser("revoke", help="revoke a token by id")
    r.add_argument("id", type=int)
    for leaf in (c, ls, r):
        _db_arg(leaf)
    p.set_defaults(func=_cmd_token)


def _cmd_token(args: argparse.Namespace) -> int:
    import dataclasses
    import time

    from app.store import StoreError

    prog = f"satcompass token {args.token_command}"
    store = _open_store(args, prog)
    try:
        if args.token_command == "create":
            tok, plaintext = store.create_token(scope=args.scope, name=args.name, by=_cli_actor())
            print(f"token {tok.id} ({tok.scope}) created; it is shown this once", file=sys.stderr)
            print(plaintext)
        elif args.token_command == "list":
            tokens = store.list_tokens()
            if args.json:
                _print_json([dataclasses.asdict(t) | {"revoked": t.revoked} for t in tokens])
            else:
                for t in tokens:
                    used = (
                        "never used"
                        if t.last_used_at is None
                        else "last used "
                        + time.strftime("%Y-%m-%d %H:%M", time.localtime(t.last_used_at))
                    )
                    state = "revoked" if t.revoked else used
                    print(f"{t.id}\t{t.scope}\t{t.name}\t{state}")
        else:
            tok = store.revoke_token(args.id, by=_cli_actor())
            print(f"token {tok.id} revoked")
    except StoreError as e:
        raise UsageError(f"{prog}: {e}") from None
    finally:
        store.close()
    return 0


# --------------------------------------------------------------------------------------------
# simulate


def _add_simulate(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulated compass, GPS and ACU: served on ptys/TCP, or written as a log",
        description="Serve a scenario's simulated devices in real time, one pseudo-terminal "
        "(--pty, the default) and/or one TCP server (--tcp) per device, until Ctrl-C; or with "
        "--log write a recorded log (and --truth the ground truth as JSON lines) as fast as "
        "possible.",
    )
    p.add_argument("--scenario", default="demo", help="bundled scenario name or TOML file")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same output)")
    p.add_argument("--list", action="store_true", help="list the bundled scenarios and exit")
    p.add_argument("--pty", action="store_true", help="one pseudo-terminal per device")
    p.add_argument(
        "--tcp",
        nargs="?",
        const="0",
        default=None,
        metavar="PORTS",
        help="TCP server per device: 0 (ephemeral, the default), a base port (compass, gps, "
        "acu on base, base+1, base+2) or compass=P,gps=P,acu=P",
    )
    p.add_argument("--host", default="127.0.0.1", help="TCP bind address")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second")
    p.add_argument("--log", default=None, metavar="OUT", help="write a recorded log ('-': stdout)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds (log: default the scenario's duration; serving: until Ctrl-C)",
    )
    p.add_argument("--truth", default=None, metavar="OUT.jsonl", help="write the ground truth")
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import math

    from app.sim import command
    from app.sim.scenario import ScenarioError, list_scenarios
    from app.sim.simulator import Simulator

    if args.list:
        for name in list_scenarios():
            print(name)
        return 0
    try:
        sim = Simulator(args.scenario, seed=args.seed)
        tcp = None if args.tcp is None else command.parse_ports(args.tcp)
    except (ScenarioError, ValueError) as e:
        raise UsageError(f"satcompass simulate: {e}") from None
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError("satcompass simulate: --duration must be a positive number")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise UsageError("satcompass simulate: --speed must be a positive number")
    with contextlib.ExitStack() as stack:
        try:
            truth = stack.enter_context(open(args.truth, "w")) if args.truth else None
            if args.log is not None:
                log = sys.stdout if args.log == "-" else stack.enter_context(open(args.log, "w"))
        except OSError as e:
            print(f"satcompass simulate: {e}", file=sys.stderr)
            return 1
        if args.log is not None:
            if args.pty or tcp is not None:
                raise UsageError("satcompass simulate: --log does not serve (drop --pty/--tcp)")
            duration = args.duration or sim.scenario.duration_s
            n = command.write_log(sim, duration, log, truth)
            if args.log != "-":
                name = sim.scenario.name
                print(f"{n} sentences, {duration:g} s of scenario {name} -> {args.log}")
            return 0
        asyncio.run(
            command.serve(
                sim,
                pty=args.pty or tcp is None,
                tcp=tcp,
                host=args.host,
                speed=args.speed,
                duration_s=args.duration,
                truth=truth,
            )
        )
    return 0


# --------------------------------------------------------------------------------------------
# record


def _add_record(sub: Any) -> None:
    p = sub.add_parser(
        "record",
        help="record what the configured sources receive, as a recorded log",
        description="Run the [[sources]] of a configuration and write every line they receive "
        "as '<t> <channel> <sentence>' (the format replay reads), flushed line by line, until "
        "--duration seconds pass or Ctrl-C.",
    )
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--out", required=True, metavar="LOG", help="log file to write (replaced)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s")
    p.set_defaults(func=_cmd_record)


def _cmd_record(args: argparse.Namespace) -> int:
    import asyncio
    import math

    from app.config import ConfigError, load_config
    from app.devices.record import record

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError("satcompass record: --duration must be a positive number")
    try:
        cfg = load_config(args.config)
    except ConfigError as e:
        raise UsageError(f"satcompass record: {e}") from None
    if not cfg.sources:
        raise UsageError(f"satcompass record: {args.config} configures no [[sources]]")
    try:
        out = open(args.out, "w", encoding="utf-8")  # noqa: SIM115 - closed below
    except OSError as e:
        print(f"satcompass record: {args.out}: {e.strerror or e}", file=sys.stderr)
        return 1
    with out:
        writer = asyncio.run(record(cfg, out, args.duration))
    per_source = ", ".join(f"{k} {v}" for k, v in sorted(writer.written.items())) or "nothing"
    print(
        f"satcompass record: {sum(writer.written.values())} lines ({per_source}) -> {args.out}",
        file=sys.stderr,
    )
    return 0


# --------------------------------------------------------------------------------------------
# replay


def _add_replay(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="run the correction engine over a recorded log, as fast as possible",
        description="Feed a recorded log ('<t> <channel> <sentence>' lines; '-' reads stdin) "
        "through the codec and the same wiring as serve (engine, deviation learning, field work, "
        "outputs to a sink) under the log's clock, without sleeping, and report the corrections "
        "and the final state; a summary of the lines read and skipped goes to stderr. --config "
        "takes a TOML file whose [engine] table sets the engine's thresholds.",
    )
    p.add_argument("log", metavar="LOG", help="recorded log file, or - for standard input")
    p.add_argument("--approval", default="auto", choices=["auto", "manual"])
    p.add_argument(
        "--satellite",
        default=None,
        metavar="NAME|LON",
        help="catalog name or id, or a longitude (default Koreasat 5, 113.0°E)",
    )
    p.add_argument("--method", default="look", choices=["look", "geodesic", "vincenty", "sphere"])
    p.add_argument("--config", default=None, metavar="FILE", help="TOML file with [engine]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--db",
        default=None,
        metavar="PATH",
        help="start from (a copy of) this database: its deviation samples, settings and last "
        "correction; it is never written (default: an empty store)",
    )
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args: argparse.Namespace) -> int:
    from app.replay import DatabaseUnreadable, load_engine_table, replay
    from app.satellites import DEFAULT_SATELLITE, resolve

    try:
        satellite = resolve(args.satellite) if args.satellite is not None else DEFAULT_SATELLITE
        config = load_engine_table(args.config) if args.config is not None else None
    except ValueError as e:
        raise UsageError(f"satcompass replay: {e}") from None
    if args.db is not None and not os.path.isfile(args.db):
        raise UsageError(f"satcompass replay: --db {args.db}: no such database")
    kw: dict[str, Any] = {
        "config": config,
        "satellite": satellite,
        "method": args.method,
        "approval": args.approval,
        "db": args.db,
    }
    try:
        if args.log == "-":
            report = replay(sys.stdin, **kw)
        else:
            with open(args.log, encoding="utf-8", errors="replace", newline="") as f:
                report = replay(f, **kw)
    except OSError as e:
        raise UsageError(f"satcompass replay: {args.log}: {e.strerror or e}") from None
    except DatabaseUnreadable as e:
        raise UsageError(f"satcompass replay: --db {e}") from None
    print(report.summary(), file=sys.stderr)
    if args.json:
        _print_json(report.as_dict())
        return 0
    print(
        f"{report.sentences} sentences ({report.rejected} rejected) in {report.elapsed_s:.3f} s "
        f"({report.rate_per_s:,.0f}/s)"
    )
    for c in report.corrections:
        reason = f"  ({c['reason']})" if c["reason"] else ""
        print(f"t={c['t']:.1f}  {c['status']:<8} {c['value_deg']:+.3f}°{reason}")
    fin = report.final
    heading = "-" if fin["heading_deg"] is None else f"{fin['heading_deg']:.2f}°"
    corr = "none" if fin["correction_deg"] is None else f"{fin['correction_deg']:+.3f}°"
    print(f"final: heading {heading}  correction {corr}  mode {fin['mode']}  {fin['state']}")
    return 0


# --------------------------------------------------------------------------------------------

_COMMANDS: tuple[Callable[[Any], None], ...] = (
    _add_azimuth,
    _add_serve,
    _add_fleet,
    _add_user,
    _add_token,
    _add_simulate,
    _add_record,
    _add_replay,
)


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
