#!/usr/bin/env python3
"""Copy the rows of a settle SQLite store into an empty settle PostgreSQL store, for
benchmarks of readers at scale on both backends (docs/BENCH.md).

    scripts/sqlite-to-pg.py STORE.db POSTGRES_URL

The PostgreSQL store must have settle's schema and no rows (`settle work --db URL` on a new
database creates it). Every column the two schemas share is copied, table by table, through
psql's COPY in CSV (numbers written by Python's shortest round-trip repr, so every REAL
arrives bit for bit; blobs as bytea hex); checkpoints are not copied (readers never read
them). The id sequences are moved past the copied ids and the tables analysed.
"""
import sqlite3
import subprocess
import sys

db, url = sys.argv[1], sys.argv[2]
TABLES = ["campaigns", "jobs", "memberships", "params", "attempts", "results", "result_values",
          "labels", "label_values", "samples", "frames"]
src = sqlite3.connect(db)


def field(v):
    """A CSV field as COPY reads it: NULL unquoted and empty, text quoted, a float by its
    shortest round-trip repr, a blob as bytea hex."""
    if v is None:
        return ""
    if isinstance(v, bytes):
        v = "\\x" + v.hex()
    if isinstance(v, str):
        return '"' + v.replace('"', '""') + '"'
    return repr(v)


def pg(sql):
    return subprocess.run(["psql", url, "-At", "-c", sql], check=True, capture_output=True, text=True).stdout


for table in TABLES:
    ours = [r[1] for r in src.execute(f"PRAGMA table_info({table})")]
    theirs = set(pg(f"SELECT column_name FROM information_schema.columns WHERE table_name = '{table}'").split())
    cols = [c for c in ours if c in theirs]
    copy = subprocess.Popen(
        ["psql", url, "-q", "-c", f"\\copy {table} ({', '.join(cols)}) FROM STDIN WITH (FORMAT csv)"],
        stdin=subprocess.PIPE, text=True,
    )
    n = 0
    for row in src.execute(f"SELECT {', '.join(cols)} FROM {table}"):
        copy.stdin.write(",".join(field(v) for v in row) + "\n")
        n += 1
    copy.stdin.close()
    if copy.wait() != 0:
        sys.exit(f"copy of {table} failed")
    print(f"{table}: {n} rows", flush=True)

for table in ("campaigns", "jobs", "attempts"):
    pg(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), (SELECT COALESCE(MAX(id), 1) FROM {table}))")
pg("ANALYZE")
print("done")
