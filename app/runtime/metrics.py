"""The runtime's metrics as Prometheus text (``GET /metrics``).

Anonymous scrapes get the process's own counters only (the engine, the streams, the store);
with a ``read`` token or a session also what names a source or an output, and the heading's
mode. The text is built from what the runtime already counts: nothing here is on the heading
path.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.runtime.service import RuntimeService


def render(rt: RuntimeService, *, full: bool = True) -> str:
    """Prometheus text. Without `full` (an anonymous scrape) only the process's own
    counters: nothing that names a source or an output, and not the heading's mode."""
    lines: list[str] = []

    def metric(name: str, kind: str, help_: str, samples: list[tuple[str, float]]) -> None:
        lines.append(f"# HELP satcompass_{name} {help_}")
        lines.append(f"# TYPE satcompass_{name} {kind}")
        for labels, v in samples:
            lines.append(f"satcompass_{name}{labels} {v}")

    def lbl(**kv: str) -> str:
        inner = ",".join(f'{k}="{_esc(v)}"' for k, v in kv.items())
        return "{" + inner + "}"

    health = [(s.name, s.health()) for s in rt.sources] if full else []
    metric("source_up", "gauge", "1 when the source's link is up",
           [(lbl(source=n), 1.0 if h.get("state") == "up" else 0.0) for n, h in health])  # fmt: skip
    metric("source_rate_per_second", "gauge", "sentences per second (sliding)",
           [(lbl(source=n), float(h.get("rate_per_s") or 0.0)) for n, h in health])  # fmt: skip
    metric("source_accepted_total", "counter", "sentences accepted",
           [(lbl(source=n), float(h.get("accepted") or 0)) for n, h in health])  # fmt: skip
    rejected = []
    for n, h in health:
        for reason, count in (h.get("rejected") or {}).items():
            rejected.append((lbl(source=n, reason=reason), float(count)))
    metric("source_rejected_total", "counter", "lines rejected, by reason", rejected)
    metric("source_no_data_total", "counter", "null sentences (well-formed, no data), not malformed",
           [(lbl(source=n), float(h.get("no_data") or 0)) for n, h in health])  # fmt: skip
    metric("source_not_decoded_total", "counter", "well-formed sentences of a type not decoded",
           [(lbl(source=n), float(h.get("ignored") or 0)) for n, h in health])  # fmt: skip
    st = rt.engine.snapshot()
    metric("engine_sentences_total", "counter", "sentences fed to the engine",
           [("", float(st.counts.get("sentences", 0)))])  # fmt: skip
    metric("engine_gate_total", "counter", "ACU samples blocked, by gate",
           [(lbl(gate=g), float(c)) for g, c in st.gate_counts.items()])  # fmt: skip
    lat = sorted(rt._latency_ns)
    if lat:
        q = [(0.5, lat[len(lat) // 2]), (0.99, lat[min(len(lat) - 1, int(len(lat) * 0.99))])]
        metric("engine_latency_seconds", "summary",
               "time from a framed line to its events handled (last 4096 lines)",
               [(lbl(quantile=str(k)), v / 1e9) for k, v in q])  # fmt: skip
    metric("engine_errors_total", "counter", "engine exceptions (should stay 0)",
           [("", float(rt._engine_errors))])  # fmt: skip
    metric("stream_clients", "gauge", "live stream clients", [("", float(rt.hub.clients))])
    metric("stream_dropped_clients_total", "counter", "stream clients dropped as too slow",
           [("", float(rt.hub.dropped_clients))])  # fmt: skip
    metric("store_failures_total", "counter", "failed store writes",
           [("", float(rt._writer.failures))])  # fmt: skip
    if not full:
        return "\n".join(lines) + "\n"
    metric("output_sentences_total", "counter", "sentences sent, per output",
           [(lbl(output=o.name), float(o.health.sent_sentences)) for o in rt.outputs])  # fmt: skip
    mode = rt.heading()["mode"]
    metric("heading_mode", "gauge", "1 for the current output mode",
           [(lbl(mode=m), 1.0 if m == mode else 0.0) for m in "AEMV"])  # fmt: skip
    return "\n".join(lines) + "\n"


def _esc(v: str) -> str:
    return v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
