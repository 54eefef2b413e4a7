#!/bin/sh
# docker/postgres.Dockerfile's entrypoint: on the first start, a cluster on the volume
# with the role ratslam (password RATSLAM_DB_PASSWORD; scram-sha-256 over the network,
# fsync and synchronous_commit on, as the map store's durability promise needs), and the
# database maps; then PostgreSQL itself, in place of this shell.
set -eu
bin=/usr/lib/postgresql/15/bin
if [ ! -s "$PGDATA/PG_VERSION" ]; then
  [ -n "${RATSLAM_DB_PASSWORD:-}" ] || { echo "ratslam-postgres: set RATSLAM_DB_PASSWORD" >&2; exit 2; }
  pwfile=$(mktemp)
  printf '%s\n' "$RATSLAM_DB_PASSWORD" > "$pwfile"
  "$bin/initdb" -D "$PGDATA" -U ratslam -E UTF8 --locale=C --auth-local=peer --auth-host=scram-sha-256 \
    --pwfile="$pwfile" > /dev/null
  rm -f "$pwfile"
  # Every address: the port is reached only on the compose project's network.
  printf 'host all all 0.0.0.0/0 scram-sha-256\nhost all all ::/0 scram-sha-256\n' >> "$PGDATA/pg_hba.conf"
  echo "CREATE DATABASE maps OWNER ratslam;" | "$bin/postgres" --single -D "$PGDATA" postgres > /dev/null
  echo "ratslam-postgres: made the cluster and the database maps"
fi
exec "$bin/postgres" -D "$PGDATA" -c listen_addresses='*' -c unix_socket_directories=/tmp -c max_connections=200
