-- satcompass store, schema version 2: field work (docs/fieldwork.md).
-- Installation surveys (where to mount the compass) and target verifications (the field check).
-- Times are UNIX seconds (REAL). Angles are degrees. JSON columns hold UTF-8 JSON text.

-- One survey = one candidate mounting position, stepped through a list of equipment states.
CREATE TABLE surveys (
    id            INTEGER PRIMARY KEY,
    position      TEXT NOT NULL,                 -- the mounting position, in the operator's words
    states_json   TEXT NOT NULL,                 -- the states in order; the first is the baseline
    duration_s    REAL NOT NULL CHECK (duration_s > 0),  -- recording time per state
    threshold_deg REAL NOT NULL CHECK (threshold_deg > 0), -- above this shift: relocate
    note          TEXT,
    status        TEXT NOT NULL DEFAULT 'open' CHECK (status IN ('open', 'finished')),
    created_by    TEXT NOT NULL,
    created_at    REAL NOT NULL,
    finished_by   TEXT,
    finished_at   REAL
);
CREATE INDEX surveys_by_created ON surveys (created_at, id);

-- The compass statistics of one state's recording (a state recorded again: the newest counts).
CREATE TABLE survey_readings (
    id          INTEGER PRIMARY KEY,
    survey_id   INTEGER NOT NULL REFERENCES surveys (id),
    state       TEXT NOT NULL,
    started_at  REAL NOT NULL,
    ended_at    REAL NOT NULL,
    samples     INTEGER NOT NULL CHECK (samples >= 0),
    mean_deg    REAL,                            -- circular mean of the raw compass heading
    std_deg     REAL,                            -- circular standard deviation
    max_dev_deg REAL,                            -- largest |sample - mean|
    recorded_by TEXT NOT NULL,
    created_at  REAL NOT NULL
);
CREATE INDEX survey_readings_by_survey ON survey_readings (survey_id, id);

-- One verification = one fixed target, measured from several vehicle headings.
CREATE TABLE verifications (
    id          INTEGER PRIMARY KEY,
    target      TEXT NOT NULL,
    azimuth_deg REAL,                            -- known true azimuth, or NULL: by position
    target_lat  REAL,
    target_lon  REAL,
    note        TEXT,
    status      TEXT NOT NULL DEFAULT 'open' CHECK (status IN ('open', 'finished')),
    created_by  TEXT NOT NULL,
    created_at  REAL NOT NULL,
    finished_by TEXT,
    finished_at REAL,
    CHECK ((azimuth_deg IS NULL) = (target_lat IS NOT NULL AND target_lon IS NOT NULL))
);
CREATE INDEX verifications_by_created ON verifications (created_at, id);

-- One measurement: the radar's relative bearing to the target and what it gave.
CREATE TABLE verification_entries (
    id              INTEGER PRIMARY KEY,
    verification_id INTEGER NOT NULL REFERENCES verifications (id),
    t               REAL NOT NULL,               -- time of the heading used
    relative_deg    REAL NOT NULL,               -- radar bearing, clockwise from the bow
    heading_deg     REAL NOT NULL,               -- corrected heading used (circular mean)
    heading_raw_deg REAL NOT NULL,               -- bare compass heading (same samples)
    average_s       REAL NOT NULL DEFAULT 0,     -- headings averaged over this long before t
    samples         INTEGER NOT NULL DEFAULT 1,  -- ... this many compass samples
    correction_deg  REAL,
    correction_id   INTEGER,
    mode            TEXT NOT NULL CHECK (mode IN ('A', 'E', 'M')),
    uncertainty_deg REAL,
    true_deg        REAL NOT NULL,               -- wrap360(heading + relative)
    known_az_deg    REAL NOT NULL,               -- the target's true azimuth from here
    error_deg       REAL NOT NULL,               -- wrap180(true - known)
    compass_error_deg REAL NOT NULL,             -- wrap180(wrap360(raw + relative) - known)
    lat             REAL,                        -- vehicle position used (by-position targets)
    lon             REAL,
    distance_m      REAL,                        -- to the target (by-position targets)
    note            TEXT,
    recorded_by     TEXT NOT NULL,
    created_at      REAL NOT NULL,
    excluded        INTEGER NOT NULL DEFAULT 0 CHECK (excluded IN (0, 1)), -- left out of the summary
    excluded_reason TEXT
);
CREATE INDEX verification_entries_by_verification ON verification_entries (verification_id, id);
