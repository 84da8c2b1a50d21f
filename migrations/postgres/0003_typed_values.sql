-- Typed values (as migrations/0009_typed_values.sql on SQLite). A sample's observables, a result's numbers and a label's metrics were JSON
-- text, read back through the database's own text-to-float conversion (SQLite's returned a
-- few values one unit in the last place off what the simulation computed) and parsed row
-- by row. From this version each observable of a sample is a column of its own, bound from
-- the f64 the simulation computed; `data` keeps only keys no column holds ('{}' for every
-- sample this version writes). A result's and a label's numbers (every number of their
-- JSON, by its dotted path: 'final.d', 'stability.dt_paper', 'd_s', ...) are rows of
-- result_values and label_values, beside the JSON they came from. The rows stored before
-- this version are moved by settle's own code when a writer first opens the database
-- (their JSON parsed exactly, in Rust: the shortest round-trip text serde_json wrote reads
-- back to the same bits), and store_upgrades records that it is done.

ALTER TABLE samples ADD COLUMN com_x DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN com_y DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN com_z DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN v_x DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN v_y DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN v_z DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN v_sed DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN drift DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN d DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN min_wall_gap DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN b DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN n_x DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN n_y DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN n_z DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN phi_deg DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN e_membrane DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN e_bending DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN e_gravity DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN e_self_repulsion DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN e_wall_repulsion DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN max_strain DOUBLE PRECISION;
ALTER TABLE samples ADD COLUMN min_self_gap DOUBLE PRECISION;

CREATE TABLE result_values (
    job_id BIGINT NOT NULL REFERENCES jobs (id),
    name TEXT NOT NULL,
    value DOUBLE PRECISION,                       -- NULL: the JSON's null (a NaN, or absent)
    PRIMARY KEY (job_id, name)
);
CREATE INDEX result_values_by_value ON result_values (name, value);

CREATE TABLE label_values (
    job_id BIGINT NOT NULL REFERENCES jobs (id),
    classifier_version BIGINT NOT NULL,
    name TEXT NOT NULL,
    value DOUBLE PRECISION,
    PRIMARY KEY (job_id, classifier_version, name)
);
CREATE INDEX label_values_by_value ON label_values (name, value);

-- Upgrades of stored rows that SQL alone cannot do exactly (see above).
CREATE TABLE store_upgrades (
    name TEXT PRIMARY KEY,
    done_at DOUBLE PRECISION NOT NULL
);

-- Series by parameter and time: the parameters by value, a job's samples by time.
CREATE INDEX params_by_value ON params (name, value, job_id);
CREATE INDEX samples_by_time ON samples (job_id, t);
-- A campaign's jobs in its order, a page at a time (settle serve).
CREATE INDEX memberships_by_seq ON memberships (campaign_id, seq);

DROP VIEW series;
CREATE VIEW series AS
SELECT s.job_id, pe.value AS e_g, pa.value AS alpha_deg, pd.value AS d0, pf.value AS phi0_deg,
       s.idx, s.t, s.com_x, s.com_y, s.com_z, s.v_x, s.v_y, s.v_z, s.v_sed, s.drift, s.d, s.min_wall_gap, s.b, s.n_x, s.n_y, s.n_z, s.phi_deg, s.e_membrane, s.e_bending, s.e_gravity, s.e_self_repulsion, s.e_wall_repulsion, s.max_strain, s.min_self_gap
FROM samples s
LEFT JOIN params pe ON pe.job_id = s.job_id AND pe.name = 'e_g'
LEFT JOIN params pa ON pa.job_id = s.job_id AND pa.name = 'alpha_deg'
LEFT JOIN params pd ON pd.job_id = s.job_id AND pd.name = 'd0'
LEFT JOIN params pf ON pf.job_id = s.job_id AND pf.name = 'phi_deg';

DROP VIEW finished;
CREATE VIEW finished AS
SELECT jp.campaign, jp.job_id, jp.e_g, jp.alpha_deg, jp.d0, jp.phi_deg, r.status, r.kind, r.t_reached,
       (SELECT v.value FROM result_values v WHERE v.job_id = r.job_id AND v.name = 'final.d') AS d_end,
       (SELECT v.value FROM result_values v WHERE v.job_id = r.job_id AND v.name = 'final.v_sed') AS v_sed_end,
       (SELECT v.value FROM result_values v WHERE v.job_id = r.job_id AND v.name = 'final.b') AS b_end,
       (SELECT v.value FROM result_values v WHERE v.job_id = r.job_id AND v.name = 'final.drift') AS drift_end
FROM job_params jp JOIN results r ON r.job_id = jp.job_id;
