#!/usr/bin/env bash
# The readers of a large finished campaign, each timed with its peak memory (docs/BENCH.md,
# "100,000 jobs end to end"):
#
#     scripts/scale-bench.sh SETTLE STORE CAMPAIGN WORKDIR
#
# STORE is an SQLite file or a postgres:// URL holding CAMPAIGN (scripts/scale-store.py and
# scripts/sqlite-to-pg.py make one of real rows). Prints a Markdown table: status, table,
# plot, atlas, report, export parquet, and settle serve's pages (the server's peak memory
# after them). Outputs go under WORKDIR. ONLY="table serve" (any of status, table, plot,
# atlas, report, export, serve) runs only those. Serve's pages: the median of three
# fetches, and the first (the server's first look at the campaign) beside it.
set -euo pipefail
settle=$1 store=$2 campaign=$3 work=$4
mkdir -p "$work"
echo "| command | s | peak MB | output |"
echo "| --- | ---: | ---: | --- |"
want() { [ -z "${ONLY:-}" ] || [[ " $ONLY " == *" $1 "* ]]; }
run() {
    local name=$1
    want "${name%% *}" || return 0
    shift
    /usr/bin/time -f "%e %M" "$settle" "$@" > "$work/out.txt" 2> "$work/err.txt" || true
    local t
    t=$(tail -1 "$work/err.txt")
    local said
    said=$(tail -1 "$work/out.txt" | cut -c1-90 | tr '|' '/')
    echo "| \`$name\` | $(echo "$t" | cut -d' ' -f1) | $(( $(echo "$t" | cut -d' ' -f2) / 1024 )) | $said |"
}
run "status" status --db "$store"
run "status --campaign" status --db "$store" --campaign "$campaign"
run "table phase-diagram" table phase-diagram --db "$store" --campaign "$campaign"
run "plot" plot --db "$store" --campaign "$campaign" --out "$work/plots"
run "atlas" atlas "$campaign" --db "$store" --out "$work/atlas.png"
rm -rf "$work/report"
run "report (paged)" report "$campaign" --db "$store" --out "$work/report"
rm -rf "$work/parquet"
run "export parquet" export parquet "$campaign" --db "$store" --out "$work/parquet"
want serve || exit 0

# settle serve's pages, each fetched three times (the median), then the server's peak memory
port=$(( 20000 + RANDOM % 20000 ))
"$settle" serve --db "$store" --bind "127.0.0.1:$port" > "$work/serve.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
for _ in $(seq 100); do
    curl -s -o /dev/null "http://127.0.0.1:$port/" && break
    sleep 0.2
done
cid=$("$settle" query --db "$store" --format csv "SELECT id FROM campaigns WHERE name = '$campaign'" | tail -1)
pages=$(( $("$settle" query --db "$store" --format csv "SELECT COUNT(*) FROM memberships WHERE campaign_id = $cid" | tail -1) / 100 ))
job=$("$settle" query --db "$store" --format csv "SELECT MIN(job_id) FROM memberships WHERE campaign_id = $cid" | tail -1)
for path in "/" "/campaigns/$cid" "/campaigns/$cid?page=$(( pages / 2 ))" "/campaigns/$cid?page=$pages" \
    "/campaigns/$cid?order=slowest" "/campaigns/$cid?order=worst" "/campaigns/$cid/live" "/jobs/$job"; do
    times=()
    for _ in 1 2 3; do
        times+=("$(curl -s -o "$work/page.html" -w "%{time_total} %{http_code} %{size_download}" "http://127.0.0.1:$port$path")")
    done
    median=$(printf "%s\n" "${times[@]}" | sort -n | sed -n 2p)
    echo "| serve \`$path\` | $(echo "$median" | cut -d' ' -f1) | | HTTP $(echo "$median" | cut -d' ' -f2), $(( $(echo "$median" | cut -d' ' -f3) / 1024 )) KB; first $(echo "${times[0]}" | cut -d' ' -f1) s |"
done
echo "| serve (the server, after its pages) | | $(( $(grep VmHWM /proc/$server/status | awk '{print $2}') / 1024 )) | |"
