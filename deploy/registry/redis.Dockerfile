# Redis for the lbd-eval stack on hosts that reach a registry: the official image with the
# entrypoint and healthcheck of the offline image (deploy/entrypoints/): REDIS_PASSWORD required,
# append-only persistence in /data, runs as redis.
# Build from the repository root (deploy/compose.registry.yml does).
FROM redis:7-bookworm
COPY deploy/entrypoints/redis-entrypoint.sh /usr/local/bin/lbd-redis-entrypoint
COPY deploy/entrypoints/redis-healthcheck.sh /usr/local/bin/lbd-healthcheck
USER 999:999
WORKDIR /data
ENTRYPOINT ["/usr/local/bin/lbd-redis-entrypoint"]
CMD []
