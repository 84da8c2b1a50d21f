-- The claim's scan: the jobs that may be claimed, in claim order, finished and cancelled
-- jobs left out, so that a claim costs the same with 100 or 100,000 jobs in the store.
-- (The claim's WHERE repeats this index's condition word for word, which is what lets
-- SQLite use a partial index.)
CREATE INDEX jobs_claimable ON jobs (priority DESC, id) WHERE state IN ('queued', 'running');
-- A job's campaigns, looked up at every claim (its checkpoint interval and snapshot_dt):
-- the primary key (campaign_id, job_id) cannot find them by job.
CREATE INDEX memberships_by_job ON memberships (job_id);
