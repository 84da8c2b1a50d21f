#!/usr/bin/env bash
# Stops the server scripts/pg-up.sh DIR started (fast shutdown); a no-op when none runs.
set -uo pipefail
dir=${1:?usage: scripts/pg-down.sh DIR}
[ -d "$dir/data" ] || exit 0
bindir=$(cat "$dir/bindir" 2>/dev/null || dirname "$(command -v pg_ctl)")
as=()
[ "$(id -u)" = 0 ] && as=(runuser -u postgres --)
"${as[@]}" "$bindir/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null 2>&1 || true
