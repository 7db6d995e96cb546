"""Deviation samples: what the compass's deviation was seen to be, heading by heading, from
which the deviation curve is fitted (app/engine, docs/deviation.md).

Theory of operation
-------------------
- A sample is one observation: at compass heading `compass_deg`, the satellite-verified
  correction was `correction_deg` (at time `t`, in a deployment, from a proposal). Samples are
  only ever added; an operator may exclude one from the fit (and take it back), which is
  audited with the reason.
- The list is newest first and leaves excluded samples out unless asked.
"""

from __future__ import annotations

from app.store.db import MAX_PAGE_SIZE, Db, Page, Where, finite, insert, need, row
from app.store.errors import StoreError
from app.store.rows import DeviationSample, to_sample


class Deviation(Db):
    """The deviation-sample methods of `Store`."""

    def add_deviation_sample(
        self,
        *,
        t: float,
        compass_deg: float,
        correction_deg: float,
        deployment_id: str | None = None,
        proposal_id: int | None = None,
        excluded: bool = False,
        by: str = "engine",
    ) -> DeviationSample:
        """One observation of the compass deviation: at compass heading `compass_deg`, the
        satellite-verified correction was `correction_deg`."""
        values = {
            "t": finite("t", t, required=True),
            "compass_deg": finite("compass_deg", compass_deg, required=True),
            "correction_deg": finite("correction_deg", correction_deg, required=True),
            "deployment_id": deployment_id,
            "proposal_id": proposal_id,
            "excluded": int(bool(excluded)),
        }
        with self._tx("add deviation sample") as c:
            new_id = insert(c, "deviation_samples", values)
            self._audit(
                c,
                by,
                "deviation_sample.add",
                new_id,
                {
                    "compass_deg": values["compass_deg"],
                    "correction_deg": values["correction_deg"],
                    "deployment_id": deployment_id,
                },
            )
            r = row(c, "deviation_samples", new_id)
        return to_sample(r)

    def set_deviation_sample_excluded(
        self, sample_id: int, excluded: bool, *, by: str, reason: str | None = None
    ) -> DeviationSample:
        """Exclude a sample from (or return it to) the deviation fit."""
        need("by", by)
        with self._tx("exclude deviation sample") as c:
            cur = c.execute(
                "UPDATE deviation_samples SET excluded = ? WHERE id = ?",
                (int(bool(excluded)), sample_id),
            )
            if cur.rowcount != 1:
                raise StoreError(f"deviation sample {sample_id} does not exist", "not_found")
            self._audit(
                c,
                by,
                "deviation_sample.exclude",
                sample_id,
                {"excluded": bool(excluded), "reason": reason},
            )
            r = row(c, "deviation_samples", sample_id)
        return to_sample(r)

    def list_deviation_samples(
        self,
        *,
        deployment_id: str | None = None,
        include_excluded: bool = False,
        since_t: float | None = None,
        until_t: float | None = None,
        limit: int = MAX_PAGE_SIZE,
        offset: int = 0,
        before_id: int | None = None,
    ) -> list[DeviationSample]:
        """Newest first; excluded samples only when asked."""
        page = Page(limit, offset, before_id)
        w = Where().equals("deployment_id", deployment_id)
        if not include_excluded:
            w.add("excluded = 0")
        w.time_range(since_t, until_t)
        return self._list("deviation_samples", to_sample, w, page)
