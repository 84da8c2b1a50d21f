-- The dashboard's reads at every live update of a 10^5-job campaign, kept off the wide
-- rows (a label's metrics, an attempt's provenance), each a covering index:
-- a campaign's labels stored since a time (the diagram reads only those), and the CPU
-- time and outcome of each job's attempts (the progress's CPU-hours and lost leases:
-- 0.14-0.18 s a query at 10^5 jobs without it, 0.07 s with it).
CREATE INDEX labels_by_time ON labels (created_at, job_id, classifier_version, label);
CREATE INDEX attempts_cpu ON attempts (job_id, outcome, cpu_s);
