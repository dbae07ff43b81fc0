-- Coordinator state (issue 5). Everything a restart needs lives here: studies with their
-- optimizer config and last GP hyperparameters, trials (which mirror the optimizer's trial list
-- one to one, by `number`), lease history, observations, events, artifact index.

CREATE TABLE studies (
    id              INTEGER PRIMARY KEY,
    name            TEXT    NOT NULL,
    state           TEXT    NOT NULL CHECK (state IN ('active', 'paused', 'completed', 'cancelled')),
    objective_kind  TEXT    NOT NULL CHECK (objective_kind IN ('rl', 'analytic')),
    config_json     TEXT    NOT NULL,  -- the validated StudyConfig as submitted
    bo_config_json  TEXT    NOT NULL,  -- skate_bo::StudyConfig (f64 values round-trip exactly)
    warm_hyper_json TEXT,              -- hyperparameters of the last GP fit (warm start)
    trial_budget    INTEGER NOT NULL,
    max_parallel    INTEGER NOT NULL,
    retries         INTEGER NOT NULL,  -- re-runs after a crash or an expired lease
    lease_ms        INTEGER NOT NULL,
    created_ms      INTEGER NOT NULL,
    updated_ms      INTEGER NOT NULL
);

CREATE TABLE trials (
    id               INTEGER PRIMARY KEY,
    study_id         INTEGER NOT NULL REFERENCES studies(id),
    number           INTEGER NOT NULL,  -- index in the optimizer's trial list (dense per study)
    source           TEXT    NOT NULL CHECK (source IN ('optimizer', 'enqueued')),
    priority         INTEGER NOT NULL,  -- enqueued designs (1) run before proposals (0)
    design_json      TEXT    NOT NULL,
    proposal_json    TEXT,              -- why the optimizer proposed it (skate_bo::ProposalKind)
    state            TEXT    NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'infeasible', 'cancelled')),
    attempts         INTEGER NOT NULL DEFAULT 0,  -- leases handed out
    failures         INTEGER NOT NULL DEFAULT 0,  -- crashed or expired attempts
    lease_id         INTEGER,           -- current lease while running, the finishing lease after
    lease_expires_ms INTEGER,
    worker           TEXT,
    progress_json    TEXT,
    j                REAL,
    j_sem            REAL,
    noise_var        REAL,              -- exactly the value told to the optimizer
    result_json      TEXT,
    checkpoint_sha   TEXT,
    metrics_sha      TEXT,
    error            TEXT,              -- exactly the reason told to the optimizer
    created_ms       INTEGER NOT NULL,
    started_ms       INTEGER,
    finished_ms      INTEGER,
    UNIQUE (study_id, number)
);
CREATE INDEX trials_queue ON trials (priority DESC, study_id, number) WHERE state = 'queued';
CREATE INDEX trials_expiry ON trials (lease_expires_ms) WHERE state = 'running';
CREATE INDEX trials_study_state ON trials (study_id, state);

CREATE TABLE leases (
    id         INTEGER PRIMARY KEY,     -- the fencing token
    trial_id   INTEGER NOT NULL REFERENCES trials(id),
    attempt    INTEGER NOT NULL,
    worker     TEXT    NOT NULL,
    started_ms INTEGER NOT NULL,
    ended_ms   INTEGER,
    outcome    TEXT                     -- succeeded, failed, infeasible, expired, released, cancelled
);
CREATE INDEX leases_trial ON leases (trial_id);

-- One row per succeeded trial, at most: the primary key is what makes a duplicated result
-- unable to add a second observation even if every other check failed.
CREATE TABLE observations (
    trial_id   INTEGER PRIMARY KEY REFERENCES trials(id),
    study_id   INTEGER NOT NULL REFERENCES studies(id),
    lease_id   INTEGER NOT NULL,
    j          REAL    NOT NULL,
    j_sem      REAL,
    created_ms INTEGER NOT NULL
);

CREATE TABLE events (
    id       INTEGER PRIMARY KEY,
    study_id INTEGER,
    trial_id INTEGER,
    kind     TEXT    NOT NULL,
    message  TEXT    NOT NULL,
    at_ms    INTEGER NOT NULL
);
CREATE INDEX events_study ON events (study_id, id);

CREATE TABLE artifacts (
    sha256     TEXT    PRIMARY KEY,
    size       INTEGER NOT NULL,
    created_ms INTEGER NOT NULL
);
