-- How many attempts a job gets at submission (its campaign's max_attempts): `settle retry`
-- gives a failed job that many again. Existing jobs take their current limit.
ALTER TABLE jobs ADD COLUMN attempts_allowed INTEGER;
UPDATE jobs SET attempts_allowed = max_attempts;
