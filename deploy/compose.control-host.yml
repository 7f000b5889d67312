# Override for the control host of a multi-host deployment (docs/operations.md, "Several worker
# machines"): publish PostgreSQL and Redis on the address worker hosts reach this host by -- a
# private network or a VPN, never the internet: both are plain TCP, protected by their passwords.
#   docker compose -f docker-compose.yml -f deploy/compose.control-host.yml up -d --wait
services:
  postgres:
    networks: [backend, frontend]
    ports:
      - ${LBD_CONTROL_ADDRESS:?set LBD_CONTROL_ADDRESS to this host's private address}:${LBD_POSTGRES_PORT:-5432}:5432
  redis:
    networks: [backend, frontend]
    ports:
      - ${LBD_CONTROL_ADDRESS:?set LBD_CONTROL_ADDRESS to this host's private address}:${LBD_REDIS_PORT:-6379}:6379
