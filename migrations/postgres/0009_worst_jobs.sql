-- The dashboard's (and the report's) worst jobs, found without reading the wide rows: the
-- results that are not completed and the undetermined labels, each a partial index that
-- holds only those (SQLite's migration 0015, the same indexes: the worst-jobs query
-- repeats each condition word for word).
CREATE INDEX results_unfinished ON results (job_id) WHERE status <> 'completed';
CREATE INDEX labels_undetermined ON labels (job_id, classifier_version) WHERE label = 'undetermined';
