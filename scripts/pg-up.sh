#!/usr/bin/env bash
# Starts a throwaway PostgreSQL server for the tests and benchmarks, and prints the URL of
# its administrative database (the tests make a database of their own on it for each test).
#
#   scripts/pg-up.sh DIR      # DIR: a new or empty folder; the server's files and socket go there
#   scripts/pg-down.sh DIR    # stops it (the folder can then be removed)
#
# The server listens on a Unix socket in DIR and on a free loopback port. Local (socket)
# connections are trusted; TCP connections need the password (user `settle`, password
# `settle-test`), so a wrong password is refused as on a real server. As root, the server
# runs as the `postgres` user (PostgreSQL refuses to run as root). Writes DIR/url. Run
# again on a DIR whose server was stopped, it starts that server again on the same port.
set -euo pipefail
dir=${1:?usage: scripts/pg-up.sh DIR}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
bindir=""
for d in /usr/lib/postgresql/*/bin; do [ -x "$d/initdb" ] && bindir=$d; done
if [ -z "$bindir" ]; then
    bindir=$(dirname "$(command -v initdb)")
fi
as=()
if [ "$(id -u)" = 0 ]; then
    id postgres >/dev/null 2>&1 || useradd --system --no-create-home postgres
    chown postgres "$dir"
    as=(runuser -u postgres --)
fi
if [ -f "$dir/port" ] && [ -d "$dir/data" ]; then
    port=$(cat "$dir/port")
    "${as[@]}" "$(cat "$dir/bindir")/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
        -o "-k $dir -p $port -c listen_addresses=127.0.0.1 -c max_connections=300" start >/dev/null \
        || { cat "$dir/server.log" >&2; exit 1; }
    cat "$dir/url"
    exit 0
fi
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
printf 'settle-test\n' >"$dir/pw"
[ "$(id -u)" = 0 ] && chown postgres "$dir/pw"
"${as[@]}" "$bindir/initdb" -D "$dir/data" -U settle --auth-local=trust --auth-host=scram-sha-256 \
    --pwfile="$dir/pw" -E UTF8 --locale=C.UTF-8 >"$dir/initdb.log" 2>&1 \
    || { cat "$dir/initdb.log" >&2; exit 1; }
"${as[@]}" "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
    -o "-k $dir -p $port -c listen_addresses=127.0.0.1 -c max_connections=300 -c fsync=on" start >/dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
echo "$bindir" >"$dir/bindir"
echo "$port" >"$dir/port"
echo "postgres://settle:settle-test@127.0.0.1:$port/postgres" | tee "$dir/url"
