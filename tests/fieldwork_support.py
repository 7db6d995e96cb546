"""Shared by the field-work tests (API, field check, browser): the simulated scenarios — one
site at Gangneung, Koreasat 5, quick ACU — and a server running one.

Imported as ``tests.fieldwork_support`` everywhere, tests/browser/ included (the repository
root is on the path)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager

import pytest

from tests.serving import Server, serve

SETTLE_ENV: Mapping[str, str] = {"SATCOMPASS_ENGINE__SETTLE_S": "1"}


def _value(v: object) -> str:
    if v == float("inf"):
        return "inf"
    return f'"{v}"' if isinstance(v, str) else str(v)


def scenario(
    name: str,
    description: str,
    deployments: Sequence[Mapping[str, object]],
    *,
    interactive: bool = False,
    mount: str | None = None,
    radar: tuple[float, float] | None = None,
) -> str:
    """A scenario at the one site: `deployments` in order (heading_deg, stay_s, drive_s);
    `mount` where the compass sits; `radar` (rotate_after_s, radiate_after_s)."""
    lines = [
        f'name = "{name}"',
        f'description = "{description}"',
        'start = "2026-12-01T01:00:00Z"',
        "duration_s = 3600",
        'satellite = "Koreasat 5"',
        *(["interactive = true"] if interactive else []),
        "",
        "[sites.gangneung]",
        "lat = 37.7720",
        "lon = 128.9470",
        "alt_m = 15.0",
    ]
    for d in deployments:
        lines += ["", "[[deployment]]", 'site = "gangneung"']
        lines += [f"{k} = {_value(v)}" for k, v in d.items()]
    lines += ["", "[compass]", "rate_hz = 10.0", *([f'mount = "{mount}"'] if mount else [])]
    lines += ["", "[gps]", "rate_hz = 2.0"]
    lines += ["", "[acu]", "rate_hz = 10.0", "init_s = 0.5", "search_s = 1.0"]
    lines += ["search_s_per_deg = 0.0", "spike_probability = 0.0"]
    if radar is not None:
        lines += ["", "[radar]", f"rotate_after_s = {radar[0]}", f"radiate_after_s = {radar[1]}"]
    return "\n".join(lines) + "\n"


def near_radar(name: str, description: str, radar: tuple[float, float]) -> str:
    """Parked at 42°, the compass mounted next to the radar units, the radar staged by `radar`."""
    return scenario(
        name,
        description,
        [{"heading_deg": 42.0, "stay_s": float("inf")}],
        interactive=True,
        mount="near_radar",
        radar=radar,
    )


@contextmanager
def serving_scenario(
    tmp_path_factory: pytest.TempPathFactory,
    name: str,
    text: str,
    env: Mapping[str, str] | None = None,
) -> Iterator[Server]:
    """A real server simulating `text` (written to <tmp>/<name>.toml), engine settling in 1 s."""
    tmp = tmp_path_factory.mktemp(name)
    path = tmp / f"{name}.toml"
    path.write_text(text)
    with serve(tmp, scenario=path, env={**SETTLE_ENV, **(env or {})}) as s:
        yield s
