#!/usr/bin/env python3
"""Clone a finished campaign of an SQLite store K times into a new campaign, for
benchmarks of readers at scale (settle report, table, export) on real rows.

    scripts/scale-store.py STORE.db CAMPAIGN K NEW_NAME [SAMPLE_EVERY]

Every job of CAMPAIGN (with its parameters, attempts, result, typed values, label and
samples) is copied K times; copy k gets the hash `HASH-k` and the parameter
`replica = k`, so each is its own job of NEW_NAME. Frames and checkpoints are not copied
(a copied job's section shows no shapes). The store is written in place: use a copy. With SAMPLE_EVERY = m (default 1) only the
samples at whole times t divisible by m are copied (m = 10 keeps 61 of a t_end = 600 run's
601), so that 10^5 jobs fit a store of a few GB.
"""
import sqlite3
import sys

db, campaign, k, new = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
every = int(sys.argv[5]) if len(sys.argv) > 5 else 1
c = sqlite3.connect(db)
c.execute("PRAGMA journal_mode=WAL")
(cid, file, definition, ci, sd) = c.execute(
    "SELECT id, file, definition, checkpoint_interval_s, snapshot_dt FROM campaigns WHERE name = ?", (campaign,)
).fetchone()
c.execute(
    "INSERT INTO campaigns (name, file, definition, checkpoint_interval_s, created_at, updated_at, snapshot_dt)"
    " VALUES (?, ?, ?, ?, 1.7e9, 1.7e9, ?)",
    (new, file, definition.replace(campaign, new, 1), ci, sd),
)
nid = c.execute("SELECT id FROM campaigns WHERE name = ?", (new,)).fetchone()[0]
jobs = [r[0] for r in c.execute("SELECT job_id FROM memberships WHERE campaign_id = ? ORDER BY seq", (cid,))]
_cols = {}


def cols(t):
    if t not in _cols:
        _cols[t] = [r[1] for r in c.execute(f"PRAGMA table_info({t})")]
    return _cols[t]


seq = 0
for rep in range(1, k + 1):
    for j in jobs:
        cur = c.execute(
            "INSERT INTO jobs (hash, spec, state, priority, attempts, max_attempts, lease_token, progress_t, t_end,"
            " last_error, created_at, updated_at) SELECT hash || '-' || ?, spec, state, priority, attempts,"
            " max_attempts, lease_token, progress_t, t_end, last_error, created_at, updated_at FROM jobs WHERE id = ?",
            (rep, j),
        )
        n = cur.lastrowid
        c.execute("INSERT INTO memberships VALUES (?, ?, ?)", (nid, n, seq))
        seq += 1
        c.execute("INSERT INTO params SELECT ?, name, value FROM params WHERE job_id = ?", (n, j))
        c.execute("INSERT INTO params VALUES (?, 'replica', ?)", (n, float(rep)))
        ac = [x for x in cols("attempts") if x not in ("id", "job_id")]
        amap = {}
        for (aid,) in c.execute("SELECT id FROM attempts WHERE job_id = ?", (j,)).fetchall():
            cur = c.execute(
                f"INSERT INTO attempts (job_id, {', '.join(ac)}) SELECT ?, {', '.join(ac)} FROM attempts WHERE id = ?",
                (n, aid),
            )
            amap[aid] = cur.lastrowid
        rc = [x for x in cols("results") if x not in ("job_id", "attempt_id")]
        for (aid,) in c.execute("SELECT attempt_id FROM results WHERE job_id = ?", (j,)).fetchall():
            c.execute(
                f"INSERT INTO results (job_id, attempt_id, {', '.join(rc)}) SELECT ?, ?, {', '.join(rc)} FROM results WHERE job_id = ?",
                (n, amap[aid], j),
            )
        for t in ("result_values", "labels", "label_values", "samples"):
            tc = [x for x in cols(t) if x != "job_id"]
            thin = f" AND CAST(t AS INTEGER) % {every} = 0 AND t = CAST(t AS INTEGER)" if t == "samples" and every > 1 else ""
            c.execute(f"INSERT INTO {t} (job_id, {', '.join(tc)}) SELECT ?, {', '.join(tc)} FROM {t} WHERE job_id = ?{thin}", (n, j))
    c.commit()
c.commit()
print(f"{new}: {seq} jobs")
