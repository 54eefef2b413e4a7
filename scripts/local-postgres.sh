# Sourced by scripts that need a PostgreSQL of their own (demo.sh --replicas,
# scale-out-bench.sh): `start_local_postgres DIR` runs Debian's postgresql-15 from a new
# cluster in DIR on a free port of 127.0.0.1 (fsync on, as in production; as the postgres
# user when run as root, since PostgreSQL refuses root), and defines `pg_uri DATABASE`,
# `pg_psql ARGS...` and `stop_local_postgres`.
pg_bindir=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)
pg_dir=
pg_port=

pg_as_owner() { if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi; }

start_local_postgres() {  # DIR
  [ -x "$pg_bindir/initdb" ] ||
    { echo "$(basename "$0"): install postgresql-15 (scripts/debian-packages-postgres.txt)" >&2; return 1; }
  pg_dir="$1/pg"
  mkdir -p "$1"
  [ "$(id -u)" = 0 ] && chown postgres "$1"
  pg_port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  pg_as_owner "$pg_bindir/initdb" -A trust -U ratslam -E UTF8 --locale=C -D "$pg_dir" >/dev/null
  pg_as_owner "$pg_bindir/pg_ctl" start -w -D "$pg_dir" -l "$1/postgresql.log" \
    -o "-p $pg_port -k $1 -c listen_addresses=127.0.0.1 -c max_connections=200" >/dev/null
}

stop_local_postgres() {
  [ -n "$pg_dir" ] && pg_as_owner "$pg_bindir/pg_ctl" stop -m fast -D "$pg_dir" >/dev/null 2>&1 || true
}

pg_uri() { echo "postgresql://ratslam@127.0.0.1:$pg_port/$1"; }
pg_psql() { command psql -qAt -h 127.0.0.1 -p "$pg_port" -U ratslam "$@"; }
