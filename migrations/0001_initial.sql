-- settle's job store. Append-only: never edit a migration once released; add a new one.
-- Times are seconds since the Unix epoch (REAL), supplied by the caller's clock.

CREATE TABLE campaigns (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    file TEXT NOT NULL,
    definition TEXT NOT NULL,            -- the campaign file's text at its last submission
    checkpoint_interval_s REAL NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);

-- One row per distinct job (identity = content hash); a job may belong to several campaigns.
CREATE TABLE jobs (
    id INTEGER PRIMARY KEY,
    hash TEXT NOT NULL UNIQUE,
    spec TEXT NOT NULL,                  -- canonical JSON, opaque to the queue
    state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    priority INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0, -- counted at claim
    max_attempts INTEGER NOT NULL,
    lease_token INTEGER NOT NULL DEFAULT 0,
    lease_owner TEXT,
    lease_expires REAL,
    progress_t REAL NOT NULL DEFAULT 0,  -- simulated time reached (heartbeats and checkpoints)
    t_end REAL NOT NULL,
    last_error TEXT,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
CREATE INDEX jobs_by_state ON jobs (state, priority DESC, id);

CREATE TABLE memberships (
    campaign_id INTEGER NOT NULL REFERENCES campaigns (id),
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    seq INTEGER NOT NULL,                -- position in the campaign's expansion order
    PRIMARY KEY (campaign_id, job_id)
);

-- Swept parameters, narrow, so SQL can filter on them without JSON functions.
CREATE TABLE params (
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    name TEXT NOT NULL,
    value REAL NOT NULL,
    PRIMARY KEY (job_id, name)
) WITHOUT ROWID;

-- Every attempt, forever.
CREATE TABLE attempts (
    id INTEGER PRIMARY KEY,
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    token INTEGER NOT NULL,              -- the job's lease token at claim (fencing)
    worker TEXT NOT NULL,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    started_at REAL NOT NULL,
    heartbeat_at REAL NOT NULL,
    ended_at REAL,
    outcome TEXT NOT NULL DEFAULT 'running'
        CHECK (outcome IN ('running', 'done', 'failed', 'released', 'lost')),
    error TEXT,
    resumed_from_t REAL,
    provenance TEXT,                     -- JSON: code version, threads, integrator settings
    wall_s REAL,
    cpu_s REAL,
    steps INTEGER,
    rejected INTEGER
);
CREATE INDEX attempts_by_job ON attempts (job_id);

CREATE TABLE checkpoints (
    id INTEGER PRIMARY KEY,
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    attempt_id INTEGER NOT NULL REFERENCES attempts (id),
    t REAL NOT NULL,
    samples INTEGER NOT NULL,            -- samples stored up to this checkpoint
    created_at REAL NOT NULL,
    checksum TEXT NOT NULL,              -- SHA-256 of data
    data BLOB NOT NULL
);
CREATE INDEX checkpoints_by_job ON checkpoints (job_id, id);

-- The time series: t plus the observables as a JSON object.
CREATE TABLE samples (
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    idx INTEGER NOT NULL,
    t REAL NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (job_id, idx)
) WITHOUT ROWID;

-- Exactly one accepted result per job, written with the transition to 'done'.
CREATE TABLE results (
    job_id INTEGER PRIMARY KEY REFERENCES jobs (id),
    attempt_id INTEGER NOT NULL REFERENCES attempts (id),
    status TEXT NOT NULL,                -- completed | numerical (a numerical outcome, with its reason)
    kind TEXT,
    reason TEXT,
    t_reached REAL NOT NULL,
    summary TEXT NOT NULL,               -- JSON
    created_at REAL NOT NULL
);

CREATE TABLE labels (
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    classifier_version INTEGER NOT NULL,
    label TEXT NOT NULL,
    metrics TEXT NOT NULL,
    created_at REAL NOT NULL,
    PRIMARY KEY (job_id, classifier_version)
);

-- One-line answers to the common questions.
CREATE VIEW job_params AS
SELECT j.id AS job_id, c.name AS campaign, m.seq, j.state, j.attempts, j.progress_t, j.t_end,
       (SELECT value FROM params p WHERE p.job_id = j.id AND p.name = 'e_g') AS e_g,
       (SELECT value FROM params p WHERE p.job_id = j.id AND p.name = 'alpha_deg') AS alpha_deg,
       (SELECT value FROM params p WHERE p.job_id = j.id AND p.name = 'd0') AS d0,
       (SELECT value FROM params p WHERE p.job_id = j.id AND p.name = 'phi_deg') AS phi_deg,
       j.hash
FROM jobs j JOIN memberships m ON m.job_id = j.id JOIN campaigns c ON c.id = m.campaign_id;

CREATE VIEW finished AS
SELECT jp.campaign, jp.job_id, jp.e_g, jp.alpha_deg, jp.d0, jp.phi_deg, r.status, r.kind, r.t_reached,
       json_extract(r.summary, '$.final.d') AS d_end,
       json_extract(r.summary, '$.final.v_sed') AS v_sed_end,
       json_extract(r.summary, '$.final.b') AS b_end,
       json_extract(r.summary, '$.final.drift') AS drift_end
FROM job_params jp JOIN results r ON r.job_id = jp.job_id;

CREATE VIEW series AS
SELECT s.job_id, s.idx, s.t,
       json_extract(s.data, '$.d') AS d,
       json_extract(s.data, '$.v_sed') AS v_sed,
       json_extract(s.data, '$.b') AS b,
       json_extract(s.data, '$.drift') AS drift,
       json_extract(s.data, '$.phi_deg') AS phi_deg,
       json_extract(s.data, '$.min_wall_gap') AS min_wall_gap
FROM samples s;
