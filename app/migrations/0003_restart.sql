-- satcompass store, schema version 3: what a restart needs to tell the truth (docs/store.md,
-- "Restart").
-- Times are UNIX seconds (REAL). JSON columns hold UTF-8 JSON text.

-- The full inputs a proposal was computed from (the engine's CorrectionInputs, with its spread
-- and uncertainty), so a pending proposal can be handed back to the engine after a restart.
ALTER TABLE proposals ADD COLUMN inputs_json TEXT;

-- An alarm's end: acknowledged (latched alarms), its condition ended, or replaced by a newer
-- alarm of the same kind. An alarm with neither cleared_at nor acknowledged_at is still open
-- and comes back after a restart.
ALTER TABLE alarms ADD COLUMN cleared_at REAL;
ALTER TABLE alarms ADD COLUMN cleared_by TEXT;
ALTER TABLE alarms ADD COLUMN cleared_reason TEXT;

-- Before this version an alarm's end was not stored: keep only the newest unacknowledged alarm
-- of each kind open, and close the older ones as replaced by it.
UPDATE alarms SET cleared_at = t, cleared_by = 'store',
    cleared_reason = 'replaced by a newer alarm of this kind (closed by schema version 3)'
WHERE cleared_at IS NULL AND acknowledged_at IS NULL
  AND id < (SELECT MAX(a.id) FROM alarms a WHERE a.kind = alarms.kind);

CREATE INDEX alarms_by_kind ON alarms (kind, id);
