-- The dashboard's (and the report's) worst jobs, found without reading the wide rows: the
-- results that are not completed and the undetermined labels, each a partial index that
-- holds only those (the worst-jobs query repeats each condition word for word, which is
-- what lets SQLite use a partial index). On the 10^5-job store with a cold file cache the
-- query read every result's summary and every label's metrics: 4.2 s; with these, 0.08 s.
CREATE INDEX results_unfinished ON results (job_id) WHERE status <> 'completed';
CREATE INDEX labels_undetermined ON labels (job_id, classifier_version) WHERE label = 'undetermined';
