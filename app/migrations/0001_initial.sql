-- satcompass store, schema version 1.
-- Applied once, in one transaction, by app/store.py (see docs/store.md, "Migration policy").
-- Times are UNIX seconds (REAL). Angles are degrees. JSON columns hold UTF-8 JSON text.

-- Every correction proposal and its fate, with the inputs it was computed from.
CREATE TABLE proposals (
    id                INTEGER PRIMARY KEY,
    t                 REAL    NOT NULL,            -- when the engine made it
    value_deg         REAL    NOT NULL,            -- the correction it proposes
    status            TEXT    NOT NULL DEFAULT 'proposed'
                      CHECK (status IN ('proposed', 'applied', 'rejected', 'superseded')),
    reason            TEXT,                        -- why the engine proposed / rejected it
    ref_az_deg        REAL,                        -- reference azimuth to the satellite
    pointing_az_deg   REAL,                        -- antenna pointing azimuth relative to bow
    compass_deg       REAL,                        -- compass heading (circular mean)
    lat               REAL,
    lon               REAL,
    alt_m             REAL,
    satellite_name    TEXT,
    satellite_lon_deg REAL,
    method            TEXT,                        -- look | geodesic | vincenty | sphere | manual
    results_json      TEXT    NOT NULL DEFAULT '[]', -- the individual results behind the mean
    deployment_id     TEXT,
    decided_by        TEXT,
    decided_at        REAL,
    decision_reason   TEXT,
    created_at        REAL    NOT NULL
);
CREATE INDEX proposals_by_t ON proposals (t, id);
CREATE INDEX proposals_by_status ON proposals (status, decided_at, id);
CREATE INDEX proposals_by_deployment ON proposals (deployment_id, t);

-- Operator actions (approve, reject, override, acknowledge, ...), with where they came from.
CREATE TABLE actions (
    id          INTEGER PRIMARY KEY,
    t           REAL NOT NULL,
    author      TEXT NOT NULL,
    role        TEXT,
    action      TEXT NOT NULL,
    target_id   TEXT,
    value_json  TEXT,
    reason      TEXT,
    remote_addr TEXT
);
CREATE INDEX actions_by_t ON actions (t, id);

-- Key -> JSON value. Keys starting with 'secret.' are kept out of listings and the audit.
CREATE TABLE settings (
    key        TEXT PRIMARY KEY,
    value_json TEXT NOT NULL,
    updated_by TEXT NOT NULL,
    updated_at REAL NOT NULL
);

CREATE TABLE users (
    id                  INTEGER PRIMARY KEY,
    name                TEXT NOT NULL UNIQUE COLLATE NOCASE,
    role                TEXT NOT NULL CHECK (role IN ('viewer', 'operator', 'admin')),
    password_hash       TEXT NOT NULL,             -- argon2id, PHC string
    created_at          REAL NOT NULL,
    created_by          TEXT NOT NULL,
    password_changed_at REAL NOT NULL,
    disabled            INTEGER NOT NULL DEFAULT 0 CHECK (disabled IN (0, 1)),
    disabled_at         REAL
);

-- API bearer tokens. Only the SHA-256 of the token is kept; the plaintext is shown once.
CREATE TABLE tokens (
    id           INTEGER PRIMARY KEY,
    name         TEXT NOT NULL,
    scope        TEXT NOT NULL CHECK (scope IN ('read', 'operate', 'admin')),
    token_sha256 TEXT NOT NULL UNIQUE,
    created_at   REAL NOT NULL,
    created_by   TEXT NOT NULL,
    last_used_at REAL,
    revoked_at   REAL,
    revoked_by   TEXT
);

-- Heading-dependent compass deviation observed at satellite-verified corrections.
CREATE TABLE deviation_samples (
    id             INTEGER PRIMARY KEY,
    t              REAL NOT NULL,
    compass_deg    REAL NOT NULL,
    correction_deg REAL NOT NULL,
    deployment_id  TEXT,
    proposal_id    INTEGER REFERENCES proposals (id),
    excluded       INTEGER NOT NULL DEFAULT 0 CHECK (excluded IN (0, 1))
);
CREATE INDEX deviation_samples_by_t ON deviation_samples (t, id);
CREATE INDEX deviation_samples_by_deployment ON deviation_samples (deployment_id, t);

CREATE TABLE alarms (
    id              INTEGER PRIMARY KEY,
    t               REAL NOT NULL,
    kind            TEXT NOT NULL,
    message         TEXT NOT NULL,
    acknowledged_by TEXT,
    acknowledged_at REAL
);
CREATE INDEX alarms_by_t ON alarms (t, id);

-- Every change made through the store: who, when, what, and the detail.
CREATE TABLE audit (
    id          INTEGER PRIMARY KEY,
    t           REAL NOT NULL,
    who         TEXT NOT NULL,
    what        TEXT NOT NULL,
    target      TEXT,
    detail_json TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX audit_by_t ON audit (t, id);
