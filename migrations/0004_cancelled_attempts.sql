-- An attempt of a cancelled job ends as 'cancelled', with its end time. SQLite cannot
-- change a CHECK constraint with ALTER TABLE, and rebuilding the table needs foreign keys
-- off, which cannot change inside the transaction sqlx runs a migration in. Widening a
-- CHECK constraint changes nothing on disk, so this uses the procedure SQLite documents
-- for it (lang_altertable.html, "Making Other Kinds Of Table Schema Changes"): edit the
-- table's CREATE statement in sqlite_schema, then reset the schema so that this
-- connection reads it again. Every stored row satisfies the old constraint and so the new.
PRAGMA writable_schema = ON;
UPDATE sqlite_schema
    SET sql = replace(sql, 'CHECK (outcome IN (''running'', ''done'', ''failed'', ''released'', ''lost''))',
                           'CHECK (outcome IN (''running'', ''done'', ''failed'', ''released'', ''lost'', ''cancelled''))')
    WHERE type = 'table' AND name = 'attempts';
PRAGMA writable_schema = RESET;
-- a real schema change bumps the schema cookie, so that other open connections (a process
-- that waited for this migration) read the new constraint too
DROP INDEX attempts_by_job;
CREATE INDEX attempts_by_job ON attempts (job_id);
-- Attempts that older versions left 'running' although their job moved on: of a cancelled
-- job they were cancelled (ended when the job was); of any other job a newer claim fenced
-- them out, so they are lost.
UPDATE attempts SET outcome = 'cancelled', error = 'the job was cancelled',
        ended_at = (SELECT updated_at FROM jobs WHERE jobs.id = attempts.job_id)
    WHERE outcome = 'running'
      AND (SELECT state FROM jobs WHERE jobs.id = attempts.job_id) = 'cancelled';
UPDATE attempts SET outcome = 'lost', error = 'a newer claim of the job fenced it out', ended_at = heartbeat_at
    WHERE outcome = 'running'
      AND token <> (SELECT lease_token FROM jobs WHERE jobs.id = attempts.job_id);
