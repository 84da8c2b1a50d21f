-- Checksums of samples and results, as frames and checkpoints have: the SHA-256 (hex) of
-- a row's content, computed by settle (crates/queue/src/integrity.rs says what it covers),
-- written with the row, checked by `settle merge` on a shard's rows and by `settle verify`.
-- NULL for rows stored before this version: counted as unchecked, never as damaged.

ALTER TABLE samples ADD COLUMN checksum TEXT;
ALTER TABLE results ADD COLUMN checksum TEXT;
