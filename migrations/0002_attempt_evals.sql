-- The cost of the work belongs to the attempt that did it, not to the result: velocity
-- evaluations per attempt (steps and rejections were already there). Results keep only
-- what the physics produced, so a resumed job's result equals an uninterrupted one's.
ALTER TABLE attempts ADD COLUMN evals INTEGER;
