#!/bin/sh
# PostgreSQL entrypoint of the lbd-eval stack, in the offline image and in the registry wrapper of
# postgres:15-bookworm alike. First start on an empty PGDATA: initdb with the superuser
# POSTGRES_USER (default lbd) and the password POSTGRES_PASSWORD (required: there is no default),
# password (scram-sha-256) authentication for every TCP client, trust only on the container's own
# unix socket (for `docker compose exec postgres pg_dump`), and the database POSTGRES_DB (default:
# the user's name). Later starts just run the server. Runs as the postgres user, never as root.
set -eu
PGDATA=${PGDATA:-/var/lib/postgresql/data}
POSTGRES_USER=${POSTGRES_USER:-lbd}
POSTGRES_DB=${POSTGRES_DB:-$POSTGRES_USER}
export PGDATA
for d in /usr/lib/postgresql/*/bin; do PATH="$d:$PATH"; done
export PATH

if [ "$(id -u)" = 0 ]; then
  echo "postgres-entrypoint: refusing to run as root; run the container as the postgres user" >&2
  exit 1
fi

if [ ! -s "$PGDATA/PG_VERSION" ]; then
  if [ -z "${POSTGRES_PASSWORD:-}" ]; then
    echo "postgres-entrypoint: POSTGRES_PASSWORD is not set; refusing to create a database" \
      "without a password (set it in .env, see docs/operations.md)" >&2
    exit 1
  fi
  case "$POSTGRES_PASSWORD" in
    *[!A-Za-z0-9._~-]*)
      echo "postgres-entrypoint: POSTGRES_PASSWORD may contain only A-Z a-z 0-9 . _ ~ -" \
        "(it is embedded in database URLs); e.g. openssl rand -hex 32" >&2
      exit 1 ;;
  esac
  mkdir -p "$PGDATA"
  chmod 0700 "$PGDATA"
  pwfile=$(mktemp)
  printf '%s\n' "$POSTGRES_PASSWORD" > "$pwfile"
  initdb --pgdata="$PGDATA" --username="$POSTGRES_USER" --pwfile="$pwfile" \
    --auth-local=trust --auth-host=scram-sha-256 --encoding=UTF8 --locale=C.UTF-8 >/dev/null
  rm -f "$pwfile"
  {
    echo "listen_addresses = '*'"
    echo "password_encryption = 'scram-sha-256'"
    echo "jit = off"
  } >> "$PGDATA/postgresql.conf"
  echo "host all all all scram-sha-256" >> "$PGDATA/pg_hba.conf"
  if [ "$POSTGRES_DB" != postgres ]; then
    echo "CREATE DATABASE \"$POSTGRES_DB\" OWNER \"$POSTGRES_USER\"" \
      | postgres --single -D "$PGDATA" postgres >/dev/null
  fi
  echo "postgres-entrypoint: initialised $PGDATA (user $POSTGRES_USER, database $POSTGRES_DB)" >&2
fi
exec postgres "$@"
