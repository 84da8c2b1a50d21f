-- `settle extend` runs a finished job on to a later t_end from its newest checkpoint. The
-- job keeps its identity (the hash of the spec it was submitted with, so resubmitting the
-- campaign finds it), its spec and t_end become the extended ones, and this column keeps
-- the t_end it was submitted with (NULL: never extended).
ALTER TABLE jobs ADD COLUMN extended_from REAL;
