"""`satcompass replay LOG --json`: the DESIGN.md contract, options, bad input (exit 2)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from tests.loggen import AcuTarget, Deployment, Log, Scenario, generate

KEYS = {"sentences", "rejected", "elapsed_s", "rate_per_s", "corrections", "final"}
ADDED_KEYS = {"lines", "skipped"}  # added to the DESIGN.md object; nothing above changed
ENTRY_KEYS = {
    "t",
    "value_deg",
    "status",
    "reason",
    "ref_az_deg",
    "pointing_az_deg",
    "compass_deg",
    "lat",
    "lon",
}
FINAL_KEYS = {"t", "heading_raw_deg", "heading_deg", "correction_deg", "mode", "state", "reason"}


def _dev(h: float) -> float:
    return 2.0 + 1.5 * math.sin(math.radians(h)) - 0.8 * math.cos(math.radians(2 * h))


def _two_sites(**kw: object) -> Scenario:
    deps = [Deployment(38.2, 128.6, 60.0), Deployment(38.204, 128.603, 240.0)]
    return Scenario(deps, deviation=_dev, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def corrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Log]:
    log = generate(_two_sites(corrupt_prob=0.05, seed=101))
    path = tmp_path_factory.mktemp("logs") / "two_sites.log"
    text = "# two deployments, 5 % corrupted lines\n\n" + log.text() + "not a log line\n"
    path.write_text(text, encoding="utf-8")
    return path, log


def _replay(capsys: pytest.CaptureFixture[str], *args: str) -> dict:  # type: ignore[type-arg]
    rc = main(["replay", *args, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    lines = out.out.splitlines()
    assert len(lines) == 1  # one JSON object
    return json.loads(lines[0])  # type: ignore[no-any-return]


def test_json_contract_and_corrections_within_a_tenth_of_truth(
    corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str]
) -> None:
    path, log = corrupted
    out = _replay(capsys, str(path))
    assert set(out) == KEYS | ADDED_KEYS
    assert out["sentences"] == len(log.lines) + 1  # every record, plus the malformed line
    # every line of the file is read: the records, the comment, the blank, the malformed one
    assert out["lines"] == len(log.lines) + 3
    assert out["skipped"] == {"comment": 1, "blank": 1, "bad_time": 1}  # "not a log line"
    n_corrupt = sum(1 for _, _, v in log.records if v is None)
    assert n_corrupt > 100
    # every corrupted line and the malformed one are rejected (a damaged line never passes)
    assert out["rejected"] == n_corrupt + 1
    assert out["elapsed_s"] > 0 and out["rate_per_s"] == pytest.approx(
        out["sentences"] / out["elapsed_s"]
    )
    applied = [c for c in out["corrections"] if c["status"] == "applied"]
    assert len(applied) == 2
    for c, tr in zip(applied, log.truth, strict=True):
        assert set(c) == ENTRY_KEYS
        assert tr.t_stop < c["t"] < tr.t_leave
        assert abs(c["value_deg"] - tr.correction_deg) <= 0.1
        assert abs(c["lat"] - tr.lat) < 1e-4 and abs(c["lon"] - tr.lon) < 1e-4
        assert c["value_deg"] == pytest.approx(
            (c["ref_az_deg"] - c["pointing_az_deg"] - c["compass_deg"] + 180) % 360 - 180,
            abs=0.02,
        )
    final = out["final"]
    assert set(final) == FINAL_KEYS
    assert final["mode"] == "A" and final["state"] == "monitoring"
    assert final["correction_deg"] == applied[-1]["value_deg"]
    assert final["t"] == pytest.approx(log.records[-1][0])
    assert abs(final["heading_deg"] - 240.0) < 0.5


def test_manual_approval_only_proposes(
    corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str]
) -> None:
    out = _replay(capsys, str(corrupted[0]), "--approval", "manual")
    statuses = {c["status"] for c in out["corrections"]}
    assert "proposed" in statuses and "applied" not in statuses
    # the first site's proposal is withdrawn when the vehicle drives off
    rejected = [c for c in out["corrections"] if c["status"] == "rejected"]
    assert rejected and rejected[0]["reason"] == "withdrawn: vehicle moved"
    assert out["final"]["mode"] == "E" and out["final"]["state"] == "awaiting_approval"


def test_satellite_option(corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str]) -> None:
    out = _replay(capsys, str(corrupted[0]), "--satellite", "Koreasat 6")
    assert out["corrections"] == []
    out = _replay(capsys, str(corrupted[0]), "--satellite", "113.0E")
    assert len([c for c in out["corrections"] if c["status"] == "applied"]) == 2
    assert main(["replay", str(corrupted[0]), "--satellite", "Nowhere-1", "--json"]) == 2
    assert "Nowhere-1" in capsys.readouterr().err


def test_method_option(corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str]) -> None:
    look = _replay(capsys, str(corrupted[0]))["corrections"][0]
    sphere = _replay(capsys, str(corrupted[0]), "--method", "sphere")["corrections"][0]
    diff = sphere["ref_az_deg"] - look["ref_az_deg"]
    assert 0.005 < abs(diff) < 0.2  # the methods differ by a few hundredths here
    assert sphere["value_deg"] - look["value_deg"] == pytest.approx(diff, abs=0.02)


def test_config_file(
    corrupted: tuple[Path, Log], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    default = _replay(capsys, str(corrupted[0]))["corrections"][0]
    cfg = tmp_path / "engine.toml"
    cfg.write_text("[server]\nport = 1\n\n[engine]\nwindow_samples = 5\nsettle_s = 5\n")
    faster = _replay(capsys, str(corrupted[0]), "--config", str(cfg))["corrections"][0]
    assert faster["t"] < default["t"] - 10.0  # windows of 5 samples fill twice as fast


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[engine]\nwindow_size = 5\n", "window_size"),
        ("[engine]\nmax_sog_kn = -1\n", "max_sog_kn"),
        ("[engine\n", "TOML"),
    ],
)
def test_bad_config_exits_2_naming_the_problem(
    corrupted: tuple[Path, Log],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    text: str,
    named: str,
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["replay", str(corrupted[0]), "--config", str(cfg), "--json"]) == 2
    err = capsys.readouterr()
    assert named in err.err and err.out == ""
    assert len(err.err.strip().splitlines()) == 1


def test_missing_files_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "none.log"), "--json"]) == 2
    assert "none.log" in capsys.readouterr().err
    log = tmp_path / "a.log"
    log.write_text("")
    assert main(["replay", str(log), "--config", str(tmp_path / "none.toml")]) == 2
    assert main(["replay", str(log), "--approval", "sometimes"]) == 2


def test_empty_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "empty.log"
    path.write_text("# nothing\n\n")
    out = _replay(capsys, str(path))
    assert out["sentences"] == 0 and out["corrections"] == []
    assert out["final"]["mode"] == "V" and out["final"]["heading_deg"] is None


def test_log_with_its_own_time_origin_and_a_wrong_satellite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    deps = [
        Deployment(38.2, 128.6, 60.0),
        Deployment(38.204, 128.603, 240.0, acu=AcuTarget(116.0, "KS6", 116.0)),
    ]
    log = generate(Scenario(deps, deviation=_dev, t0=0.0, compass_kind="HDM", seed=103))
    path = tmp_path / "origin0.log"
    path.write_text(log.text())
    out = _replay(capsys, str(path))
    applied = [c for c in out["corrections"] if c["status"] == "applied"]
    assert len(applied) == 1 and applied[0]["t"] < log.truth[0].t_leave
    assert abs(applied[0]["value_deg"] - log.truth[0].correction_deg) <= 0.1
    assert out["final"]["mode"] == "E"  # stale after the move, nothing at the wrong satellite


def test_plain_output(corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(corrupted[0])]) == 0
    out = capsys.readouterr().out
    assert "applied" in out and "mode A" in out and "rejected" in out


def test_replay_reads_a_log_exactly_as_iter_log_does() -> None:
    """The fast path for plain records and the codec's reader agree on every line."""
    from collections import Counter

    from app.nmea.logfile import LogError, LogRecord, iter_log
    from app.replay import replay

    hdt = "$HCHDT,10.0,T*1F"
    lines = [
        "# comment",
        "",
        "   ",
        f"1 compass {hdt}",
        f"1.5\tcompass\t{hdt}  \r\n",
        f"+2 compass {hdt}",
        f"-0.5 compass {hdt}",  # t going back: an outlier
        f".5e1 compass {hdt}",  # not a plain decimal
        f"nan compass {hdt}",
        f"inf compass {hdt}",
        f"3. compass {hdt}",
        f"٣.٥ compass {hdt}",  # Arabic-Indic digits: Unicode decimal digits
        f"4 radar {hdt}",
        "5 compass",
        f"1_0 compass {hdt}",
        "6 gps $GPTXT,01,01,02,hello world*00",
        f"{'9' * 400} compass {hdt}",  # overflows to inf
        f"86407 compass {hdt}",  # a day ahead: an outlier
        f"7 acu {hdt} trailing words",
    ]
    skipped: dict[str, int] = {}
    got = list(iter_log(lines, skipped))
    expected_records = [(r.t, r.channel) for r in got if isinstance(r, LogRecord)]
    expected_errors = Counter(r.reason for r in got if isinstance(r, LogError))
    assert expected_errors["time_outlier"] == 2 and expected_errors["bad_time"] >= 3
    names = {"format": "malformed", "bad_channel": "unknown_channel"}
    expected_skipped = {names.get(k, k): v for k, v in expected_errors.items()} | skipped

    seen: list[tuple[float, str]] = []
    from app.runtime import Runtime

    orig = Runtime.feed_at

    def recording(self: Runtime, t: float, role: str, result: object, raw: str) -> None:
        seen.append((t, role))
        orig(self, t, role, result, raw)

    Runtime.feed_at = recording  # type: ignore[method-assign]
    try:
        report = replay(lines)
    finally:
        Runtime.feed_at = orig  # type: ignore[method-assign]
    assert seen == expected_records
    assert report.skipped == expected_skipped
    assert report.lines == len(lines)
    assert report.sentences == len(expected_records) + sum(expected_errors.values())


def test_corrupted_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A tenth of the lines damaged (flipped, dropped or junk characters, truncations), plus
    garbage lines: every damaged line is counted as rejected and none moves a correction."""
    sc = _two_sites(corrupt_prob=0.10, seed=107)
    log = generate(sc)
    garbage = ["\x00\x00\x00", "12 compass", "abc gps $GPGGA", "13 acu $PSATS,,,*00", "14 gps x"]
    path = tmp_path / "damaged.log"
    path.write_text(log.text() + "\n".join(garbage) + "\n", encoding="utf-8")
    clean = tmp_path / "clean.log"
    clean.write_text(generate(_two_sites(seed=107)).text(), encoding="utf-8")
    out = _replay(capsys, str(path))
    ref = _replay(capsys, str(clean))
    n_corrupt = sum(1 for _, _, v in log.records if v is None)
    assert n_corrupt > 300
    assert out["rejected"] == n_corrupt + len(garbage)
    assert ref["rejected"] == 0
    applied = [c for c in out["corrections"] if c["status"] == "applied"]
    applied_ref = [c for c in ref["corrections"] if c["status"] == "applied"]
    assert len(applied) == len(applied_ref) == 2
    for c, tr in zip(applied, log.truth, strict=True):
        assert abs(c["value_deg"] - tr.correction_deg) <= 0.1


@pytest.mark.parametrize("content", [None, "junk", "newer"])
def test_a_db_that_cannot_be_read_exits_2_in_one_line(
    corrupted: tuple[Path, Log],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    content: str | None,
) -> None:
    import sqlite3

    from app.store import Store

    db = tmp_path / "shelter.db"
    if content == "junk":
        db.write_bytes(b"this is no database\n" * 40)
    elif content == "newer":  # a database from a later satcompass
        Store(db).close()
        with sqlite3.connect(db) as c:
            c.execute("INSERT INTO schema_version VALUES (999, '9999_future.sql', 0.0)")
    assert main(["replay", str(corrupted[0]), "--db", str(db), "--json"]) == 2
    err = capsys.readouterr()
    assert err.out == "" and "--db" in err.err and "shelter.db" in err.err
    assert len(err.err.strip().splitlines()) == 1


def test_db_starts_from_the_shelters_learned_curve_and_is_not_written(
    corrupted: tuple[Path, Log], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With a good curve in the database, the first deployment gets an estimated correction
    before the satellite verifies it; without --db the store starts empty: no estimate."""
    from app.store import Store

    db = tmp_path / "shelter.db"
    store = Store(db)
    for i, h in enumerate(range(0, 360, 30)):
        store.add_deviation_sample(
            t=1_796_000_000.0 + i,
            compass_deg=float(h),
            correction_deg=-_dev(h),
            deployment_id="old",
        )
    store.close()
    before = db.read_bytes()
    fresh = _replay(capsys, str(corrupted[0]))
    learned = _replay(capsys, str(corrupted[0]), "--db", str(db))
    assert db.read_bytes() == before
    assert all(c["ref_az_deg"] is not None for c in fresh["corrections"])
    first = learned["corrections"][0]
    assert first["status"] == "applied" and first["ref_az_deg"] is None  # the estimate
    assert first["reason"] == "deviation curve"
    # the satellite-verified corrections are the same either way
    verified = [c["value_deg"] for c in learned["corrections"] if c["ref_az_deg"] is not None]
    assert verified == [c["value_deg"] for c in fresh["corrections"]]


def test_the_environment_does_not_reach_the_replay(
    corrupted: tuple[Path, Log], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """serve's SATCOMPASS_* settings (a shelter's environment) give the replay neither
    sources nor other options: --approval auto still applies."""
    monkeypatch.setenv("SATCOMPASS_APPROVAL", "manual")
    monkeypatch.setenv(
        "SATCOMPASS_SOURCES",
        '[{"name": "c", "role": "compass", "kind": "tcp", "host": "127.0.0.1", "port": 9}]',
    )
    out = _replay(capsys, str(corrupted[0]))
    assert len([c for c in out["corrections"] if c["status"] == "applied"]) == 2


def test_the_replays_output_sends_what_a_timer_per_output_would_send_at_the_same_times(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Under the log's clock the loop reads each output's due time instead of re-arming a
    timer per sample; every send (fresh, held, keep-alive, not valid after a silence, after
    a day's gap) must be the one a timer armed by the runtime would have made, at its time."""
    import app.replay as replay_mod

    lines = generate(_two_sites(seed=7)).lines
    compass = [i for i, line in enumerate(lines) if line.split()[1] == "compass"]
    silent = set(compass[1000:1050])  # 5 s without a compass: repeats, then THS V
    t_gap = float(lines[compass[len(compass) * 2 // 3]].split()[0])
    log = [line for i, line in enumerate(lines) if i not in silent]
    log = [  # a day without any line in the middle: the timers of the silence fire once
        (f"{float(line.split()[0]) + 86400.0:.3f} {line.split(None, 1)[1]}")
        if float(line.split()[0]) >= t_gap
        else line
        for line in log
    ]
    # and a compass faster than the output's rate: headings held under the cap
    log += [
        f"{t_gap + 86400.0 + 400.0 + 0.02 * k:.3f} compass $HCHDT,1{k % 3}.0,T" for k in range(50)
    ]

    def stream(loop_cls: type) -> list[tuple[float, bytes]]:
        got: list[tuple[float, bytes]] = []
        loops: list[Any] = []

        class Loop(loop_cls):  # type: ignore[misc, valid-type]
            def __init__(self, t0: float) -> None:
                super().__init__(t0)
                loops.append(self)

        def sink(self: Any, data: bytes) -> None:
            got.append((loops[0].now, data))

        monkeypatch.setattr(replay_mod, "SimLoop", Loop)
        monkeypatch.setattr(replay_mod._Sink, "send", sink)
        replay_mod.replay(log)
        return got

    class TimerLoop(replay_mod.SimLoop):
        watch_output = None  # the runtime then arms a timer per output, as on a real loop

    watched, timed = stream(replay_mod.SimLoop), stream(TimerLoop)
    assert watched == timed
    modes = {data.rstrip().rsplit(b",", 1)[-1][:1] for _, data in watched}  # THS's mode
    assert b"V" in modes and modes & {b"A", b"E"}  # valid headings, and V after the silence
    times = [t for t, _ in watched]
    assert times == sorted(times)
