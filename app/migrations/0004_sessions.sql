-- Console sessions kept on the server (issue #15): the cookie carries a random 256-bit id,
-- this table its SHA-256. A session ends (ended_at, ended_why) at logout and when its user's
-- password, role or enabled state changes; an ended session never comes back.
CREATE TABLE sessions (
    id           INTEGER PRIMARY KEY,
    sid_sha256   TEXT NOT NULL UNIQUE,
    user_id      INTEGER NOT NULL REFERENCES users (id),
    created_at   REAL NOT NULL,
    expires_at   REAL NOT NULL,
    remote       TEXT,
    ended_at     REAL,
    ended_why    TEXT
);
CREATE INDEX sessions_live_by_user ON sessions (user_id) WHERE ended_at IS NULL;

-- `satcompass user unlock NAME` and the console's "lift" write here; the server clears its
-- in-memory sign-in throttle for that (folded) name when it sees a new row.
CREATE TABLE login_unlocks (
    id         INTEGER PRIMARY KEY,
    name_fold  TEXT NOT NULL,
    at         REAL NOT NULL,
    by         TEXT NOT NULL
);
