#!/bin/sh
# Healthy = the server accepts connections to the stack's database on its TCP port.
set -eu
for d in /usr/lib/postgresql/*/bin; do PATH="$d:$PATH"; done
POSTGRES_USER=${POSTGRES_USER:-lbd}
exec pg_isready --quiet --host=127.0.0.1 --port=5432 --username="$POSTGRES_USER" \
  --dbname="${POSTGRES_DB:-$POSTGRES_USER}"
