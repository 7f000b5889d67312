# PostgreSQL for the lbd-eval stack on hosts that reach a registry: the official image with the
# entrypoint and healthcheck of the offline image (deploy/entrypoints/), so docker-compose.yml
# treats both alike (POSTGRES_PASSWORD required, scram-sha-256 over TCP, runs as postgres).
# Build from the repository root (deploy/compose.registry.yml does).
FROM postgres:15-bookworm
COPY deploy/entrypoints/postgres-entrypoint.sh /usr/local/bin/lbd-postgres-entrypoint
COPY deploy/entrypoints/postgres-healthcheck.sh /usr/local/bin/lbd-healthcheck
USER 999:999
ENTRYPOINT ["/usr/local/bin/lbd-postgres-entrypoint"]
CMD []
