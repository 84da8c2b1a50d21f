#!/usr/bin/env bash
# Frames in the database against frames in files (issue 26): on a copy of a real store,
# the store's size, a consistent copy (`settle backup`, SQLite's VACUUM INTO, which is what
# `settle export-shards` makes of the store for each shard), the move into files and back,
# and the readers of frames (`settle export vtk` of one job, `settle report` of the
# campaign), each with /usr/bin/time; the frames' bits compared after the round trip.
#
#   scripts/frames-bench.sh SETTLE STORE CAMPAIGN JOB DIR
set -euo pipefail
settle=$(realpath "$1"); store=$2; campaign=$3; job=$4; dir=$5
rm -rf "$dir"; mkdir -p "$dir"; dir=$(realpath "$dir")
t() { local what=$1; shift; /usr/bin/time -f "$what: %e s, %M KB" "$@" >"$dir/last.out" 2>"$dir/last.err" || { cat "$dir/last.err"; exit 1; }; tail -1 "$dir/last.err"; }
size() { stat -c %s "$1"; }
cp "$store" "$dir/db.db"
"$settle" work --db "$dir/db.db" --progress never >/dev/null   # migrated to this binary's schema (no job is queued)
sqlite3 "$dir/db.db" "SELECT j.hash, f.idx, f.checksum, hex(f.data) FROM frames f JOIN jobs j ON j.id = f.job_id ORDER BY 1, 2" | sha256sum >"$dir/frames.before"
echo "frames: $(sqlite3 "$dir/db.db" "SELECT COUNT(*) || ' rows, ' || SUM(LENGTH(data)) || ' bytes of numbers' FROM frames")"
echo "## frames in the database"
echo "store file: $(size "$dir/db.db") bytes"
t "backup" "$settle" backup --db "$dir/db.db" "$dir/copy-in-db.db"
echo "backup file: $(size "$dir/copy-in-db.db") bytes"
t "export vtk (job $job)" "$settle" export vtk "$job" --db "$dir/db.db" --out "$dir/vtk-db"
t "report" "$settle" report "$campaign" --db "$dir/db.db" --sections 120 --out "$dir/report-db.html"
echo "## moved into files"
t "settle frames --to files" "$settle" frames --db "$dir/db.db" --to files
cat "$dir/last.out"
echo "files: $(find "$dir/db.db.frames" -name '*.npy' | wc -l), $(du -sb "$dir/db.db.frames" | cut -f1) bytes on disk (du -sb)"
t "backup" "$settle" backup --db "$dir/db.db" "$dir/copy-in-files.db"
echo "backup file: $(size "$dir/copy-in-files.db") bytes (the store file keeps its size, $(size "$dir/db.db") bytes, until VACUUM: its free pages are reused)"
t "export vtk (job $job)" "$settle" export vtk "$job" --db "$dir/db.db" --out "$dir/vtk-files"
diff -r "$dir/vtk-db" "$dir/vtk-files" >/dev/null && echo "VTK series identical"
t "report" "$settle" report "$campaign" --db "$dir/db.db" --sections 120 --out "$dir/report-files.html"
cmp -s "$dir/report-db.html" "$dir/report-files.html" && echo "report identical" || echo "report differs (its timestamps?): $(cmp "$dir/report-db.html" "$dir/report-files.html" | head -1)"
echo "## back into the database"
t "settle frames --to database" "$settle" frames --db "$dir/db.db" --to database
cat "$dir/last.out"
sqlite3 "$dir/db.db" "SELECT j.hash, f.idx, f.checksum, hex(f.data) FROM frames f JOIN jobs j ON j.id = f.job_id ORDER BY 1, 2" | sha256sum >"$dir/frames.after"
cmp -s "$dir/frames.before" "$dir/frames.after" && echo "every frame's bits as before the round trip"
