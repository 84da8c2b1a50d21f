-- The grace a lease gets after the store was unreachable: when a claimer that has just
-- found the server unreachable (PostgreSQL) does the bookkeeping of expired leases, each
-- lease that expired meanwhile is extended once by a lease, so that its holder, computing
-- on while it could not renew, renews it when it is back (the fence by token makes that
-- safe); grace_at records when. An attempt lost after its grace is not counted against
-- max_attempts (the store's outage, not the job, cost it).

ALTER TABLE attempts ADD COLUMN grace_at DOUBLE PRECISION;
