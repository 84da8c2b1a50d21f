-- Frames in files beside the store (issue 26; queue::frames): the store's settings (one
-- so far, `frames_dir`: the absolute path of the folder that new frames are written to),
-- each frame row saying whether its numbers are in its data (0) or in the content-addressed
-- file of its checksum in that folder (1, data empty), and the files' checksums indexed
-- for the removal of files no row names.
CREATE TABLE store_settings (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
ALTER TABLE frames ADD COLUMN in_file INTEGER NOT NULL DEFAULT 0;
CREATE INDEX frames_in_files ON frames (checksum) WHERE in_file = 1;
