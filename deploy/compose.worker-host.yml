# Override for a worker host of a multi-host deployment (docs/operations.md, "Several worker
# machines"): only workers run here, against the control host's PostgreSQL and Redis. Use the
# control host's .env (same passwords, LBD_CONTROL_ADDRESS) and start the workers alone:
#   deploy/host-setup.sh
#   docker compose -f docker-compose.yml -f deploy/compose.worker-host.yml \
#     up -d --no-deps --scale worker=2 worker
services:
  worker:
    environment:
      LBD_DATABASE_URL: postgresql+psycopg://lbd:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see deploy/env.example)}@${LBD_CONTROL_ADDRESS:?set LBD_CONTROL_ADDRESS to the control host's private address}:${LBD_POSTGRES_PORT:-5432}/lbd
      LBD_REDIS_URL: redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD in .env (see deploy/env.example)}@${LBD_CONTROL_ADDRESS:?set LBD_CONTROL_ADDRESS to the control host's private address}:${LBD_REDIS_PORT:-6379}/0
    # postgres, redis and migrate run on the control host, not here
    depends_on: !reset {}
    # a network with a route to the control host (backend has none, by design)
    networks: !override [egress]

networks:
  egress: {}
