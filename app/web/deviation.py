"""Console page ``/deviation``: the learned compass deviation curve.

Thin, like the rest of the console: it asks the runtime for the curve (``Runtime.deviation``),
draws it as server-side SVG with the helpers of :mod:`app.web.plots` (no script, no inline
style), and lists the coefficients, the quality and the samples with their residuals. An
operator may reset the curve (the compass was moved or replaced) with a reason, in two steps:
the first POST answers with a confirmation, the second carries ``confirm=yes``. Viewers see no
button, and their POST is refused (403).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Final

from fastapi import APIRouter, Request
from fastapi.responses import Response
from markupsafe import Markup

from app.faces.security import remote_of
from app.web import plots, views
from app.web.pages import AsOperator, Me, Viewer, form_field, render_page, runtime_call, to_login

router = APIRouter(include_in_schema=False)

SAMPLES_SHOWN: Final = 100
COEFFICIENTS: Final = (
    ("A", "constant (mounting offset, variation error)"),
    ("B", "sin c — semicircular (hard iron)"),
    ("C", "cos c — semicircular (hard iron)"),
    ("D", "sin 2c — quadrantal (soft iron)"),
    ("E", "cos 2c — quadrantal (soft iron)"),
)


def _heading_axis(out: list[str]) -> None:
    pw = plots.W - plots.LEFT - plots.RIGHT
    f = plots.svg_num
    for h in range(0, 361, 45):
        x = plots.LEFT + pw * h / 360.0
        out.append(
            f'<line class="plot-grid" x1="{f(x)}" x2="{f(x)}" y1="{f(plots.TOP)}"'
            f' y2="{f(plots.H - plots.BOTTOM)}"/>'
        )
        out.append(
            f'<text class="plot-tick" x="{f(x)}" y="{f(plots.H - plots.BOTTOM + 14)}"'
            f' text-anchor="middle">{h:03d}°</text>'
        )


def _scales(lo: float, hi: float) -> tuple[Any, Any]:
    pw, ph = plots.W - plots.LEFT - plots.RIGHT, plots.H - plots.TOP - plots.BOTTOM

    def sx(x: float) -> float:
        return plots.LEFT + pw * min(360.0, max(0.0, x)) / 360.0

    def sy(y: float) -> float:
        return plots.TOP + ph * (1 - (y - lo) / (hi - lo))

    return sx, sy


def curve_plot(curve: Sequence[Mapping[str, float]], samples: Sequence[plots.Point]) -> str:
    """The curve (line), its ±1σ prediction band (dashed) and the samples (dots): correction
    against compass heading."""
    out = plots.frame("Deviation curve: correction against compass heading", "compass heading",
                       "correction")  # fmt: skip
    if not curve and not samples:
        return plots.empty(out, "no deviation samples yet")
    values = [p.y for p in samples]
    for c in curve:
        u = c.get("uncertainty_deg", 0.0)
        values += [c["correction_deg"] - u, c["correction_deg"] + u]
    lo, hi = plots.y_range(values)
    plots.y_axis(out, lo, hi)
    _heading_axis(out)
    sx, sy = _scales(lo, hi)
    f = plots.svg_num
    if curve:
        for sign in (-1.0, 1.0):
            if all("uncertainty_deg" in c for c in curve):
                band = " ".join(
                    f"{f(sx(c['compass_deg']))},"
                    f"{f(sy(c['correction_deg'] + sign * c['uncertainty_deg']))}"
                    for c in curve
                )
                out.append(
                    f'<polyline class="plot-grid plot-band" stroke-dasharray="4 3" fill="none"'
                    f' points="{band}"/>'
                )
        line = " ".join(f"{f(sx(c['compass_deg']))},{f(sy(c['correction_deg']))}" for c in curve)
        out.append(f'<polyline class="plot-line" points="{line}"><title>fitted curve</title>'
                   "</polyline>")  # fmt: skip
    plots.marks(out, [(sx(p.x), sy(p.y), p) for p in samples])
    out.append("</svg>")
    return "".join(out)


def residual_plot(residuals: Sequence[plots.Point]) -> str:
    """Residual (sample − curve) against compass heading."""
    out = plots.frame("Residuals: sample minus curve", "compass heading", "residual")
    if not residuals:
        return plots.empty(out, "no fitted curve")
    lo, hi = plots.y_range([p.y for p in residuals])
    plots.y_axis(out, lo, hi)
    _heading_axis(out)
    sx, sy = _scales(lo, hi)
    plots.marks(out, [(sx(p.x), sy(p.y), p) for p in residuals])
    out.append("</svg>")
    return "".join(out)


def _points(dev: Mapping[str, Any]) -> tuple[list[plots.Point], list[plots.Point]]:
    samples, residuals = [], []
    for s in dev.get("samples") or []:
        c, v = views.num(s.get("compass_deg")), views.num(s.get("correction_deg"))
        if c is None or v is None:
            continue
        label = f"#{s.get('id')} {views.clock(s.get('t'))}  compass {c:.1f}°  {v:+.2f}°"
        r = views.num(s.get("residual_deg"))
        if r is not None:
            label += f"  residual {r:+.2f}°"
            residuals.append(plots.Point(c, r, "applied", label))
        samples.append(plots.Point(c, v, "applied", label))
    return samples, residuals


def _page_for(
    request: Request,
    me: Me,
    *,
    message: str | None = None,
    error: str | None = None,
    reason: str = "",
    status_code: int = 200,
) -> Response:
    rt = request.app.state.runtime
    dev: dict[str, Any] = rt.deviation()
    samples, residuals = _points(dev)
    coefficients = dev.get("coefficients") or {}
    cond = views.num(dev.get("condition"))
    return render_page(
        request,
        "deviation.html",
        me,
        "deviation",
        status_code=status_code,
        dev=dev,
        coefficients=[(k, text, coefficients.get(k)) for k, text in COEFFICIENTS],
        condition_text="—" if cond is None else f"{cond:.1f}",
        rms_text=views.deg(dev.get("rms_deg"), 2),
        sigma_text=views.deg(dev.get("sigma_deg"), 2),
        samples=(dev.get("samples") or [])[:SAMPLES_SHOWN],
        plot_curve=Markup(curve_plot(dev.get("curve") or [], samples)),
        plot_residuals=Markup(residual_plot(residuals)),
        message=message,
        error=error,
        reason=reason,
    )


@router.get("/deviation")
async def deviation_page(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    return _page_for(request, me)


@router.post("/deviation/reset")
async def deviation_reset(request: Request, acting: AsOperator) -> Response:
    if isinstance(acting, Response):
        return acting
    me, form = acting
    reason = form_field(form, "reason")
    if not reason:
        return _page_for(
            request,
            me,
            error="Give a reason (for example: compass moved to the shelter ceiling).",
            status_code=422,
        )
    rt = request.app.state.runtime
    if form_field(form, "confirm") != "yes":
        n = len(rt.deviation().get("samples") or [])
        return render_page(
            request,
            "deviation_confirm.html",
            me,
            "deviation",
            lines=[
                f"All {n} current sample{'' if n == 1 else 's'} will be excluded from the fit "
                f"— reason: “{reason}”.",
                "Estimated corrections stop until new satellite-verified corrections cover "
                "enough headings again. Satellite-verified corrections are not affected.",
            ],
            reason=reason,
        )
    result, err, code = await runtime_call(
        rt.deviation_reset(reason, me.name, remote_of(request), role=me.role)
    )
    if err:
        return _page_for(request, me, error=err, status_code=code, reason=reason)
    n = int((result or {}).get("excluded") or 0)
    return _page_for(
        request,
        me,
        message=f"Deviation curve reset by {me.name}: {n} sample{'' if n == 1 else 's'} "
        f"excluded ({reason}).",
    )
