-- A campaign's results by the time they were stored (the dashboard's throughput, read at
-- every live update): a covering index, so that the minimum, maximum and histogram of
-- created_at never read the results' rows, whose summaries hold every final position
-- (15 KB a job at n = 25: 0.9 s a query at 10^5 jobs, twice a page, without it).
CREATE INDEX results_by_time ON results (job_id, created_at);
