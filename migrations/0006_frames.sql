-- Frames: a job's node positions at chosen times (its campaign's run.snapshot_dt), stored
-- with the samples they were taken at, so that a checkpoint writes both in one transaction
-- and a resumed attempt truncates and recomputes both. A job in several campaigns takes
-- the smallest positive snapshot_dt of them.
ALTER TABLE campaigns ADD COLUMN snapshot_dt REAL NOT NULL DEFAULT 10;
CREATE TABLE frames (
    job_id INTEGER NOT NULL REFERENCES jobs (id),
    idx INTEGER NOT NULL,                -- the index of the sample it was taken at
    t REAL NOT NULL,
    nodes INTEGER NOT NULL,
    checksum TEXT NOT NULL,              -- SHA-256 of data
    data BLOB NOT NULL,                  -- 3 * nodes little-endian f64: x, y, z of node 0, 1, ...
    PRIMARY KEY (job_id, idx)
);
