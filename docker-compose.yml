# lbd-eval on one production host: api + scalable workers + PostgreSQL + Redis.
#
#   cp deploy/env.example .env   # then set POSTGRES_PASSWORD and REDIS_PASSWORD (no defaults)
#   deploy/host-setup.sh         # once per host, as root: run directories, mount propagation
#   lbd images build             # offline images (or: -f deploy/compose.registry.yml build)
#   lbd runner build             # the controller runner image the workers start
#   docker compose up -d --scale worker=2
#
# The database is the source of truth; Redis only carries Celery's messages. Migrations run once,
# in the one-shot `migrate` service, before the api and the workers start. The worker drives the
# HOST's Docker engine (its socket is mounted into the worker and nowhere else) to start each
# controller in a container with no network at all, so controllers cannot reach this stack's
# networks, the api, postgres, redis or the socket. Paths the engine bind-mounts into controller
# containers must exist on the host, so the worker shares two host directories at the same paths.
# See docs/operations.md for every variable, backups, upgrades and multi-host workers.

name: ${LBD_PROJECT:-lbd}

x-app: &app
  image: ${LBD_APP_IMAGE:-lbd-eval/app:latest}
  init: true
  restart: unless-stopped
  read_only: true
  tmpfs:
    - /tmp:size=256m,mode=1777
  security_opt:
    - no-new-privileges:true
  cap_drop:
    - ALL
  volumes:
    - blobs:/var/lib/lbd/data
    - &allowlist
      type: bind
      source: ${LBD_RUNNER_ALLOWLIST_FILE:-./deploy/runner-allowlist.json}
      target: /etc/lbd/runner-allowlist.json
      read_only: true
  networks:
    - backend
  logging:
    driver: json-file
    options:
      max-size: 20m
      max-file: "5"

x-app-env: &app-env
  LBD_DATA_DIR: /var/lib/lbd/data
  LBD_DATABASE_URL: postgresql+psycopg://lbd:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see deploy/env.example)}@postgres:5432/lbd
  LBD_QUEUE: celery
  LBD_REDIS_URL: redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD in .env (see deploy/env.example)}@redis:6379/0
  LBD_RUNNER: docker
  LBD_LEASE_SECONDS: ${LBD_LEASE_SECONDS:-6}
  LBD_HEARTBEAT_SECONDS: ${LBD_HEARTBEAT_SECONDS:-1.5}
  LBD_JANITOR_SECONDS: ${LBD_JANITOR_SECONDS:-1}
  LBD_MAX_ATTEMPTS: ${LBD_MAX_ATTEMPTS:-3}
  LBD_DRAIN_SECONDS: ${LBD_DRAIN_SECONDS:-30}
  # which image names a submission's `metadata` may give (the same file in the api and every
  # worker: uploads are checked against it, workers resolve images with it)
  LBD_RUNNER_ALLOWLIST: /etc/lbd/runner-allowlist.json
  # controller limits: passed on only when set in .env (else the settings' defaults; above the
  # server caps they are lowered, nonsense stops the service: docs/configuration.md)
  LBD_ROBO_MEMORY_BYTES:
  LBD_ROBO_PIDS:
  LBD_ROBO_CPUS:
  LBD_ROBO_TMP_BYTES:
  LBD_ROBO_SHM_BYTES:
  # cores reserved for timed ROBO episodes (auto: all but cpu 0 on hosts with more than two);
  # the api and the workers' bookkeeping run on the others (docs/configuration.md)
  LBD_RESERVED_CORES:

services:
  postgres:
    image: ${LBD_POSTGRES_IMAGE:-lbd-eval/postgres:latest}
    restart: unless-stopped
    read_only: true
    tmpfs:
      - /tmp:size=64m,mode=1777
      - /run/postgresql:size=1m,uid=999,gid=999,mode=2775
    shm_size: 256m
    stop_signal: SIGINT
    stop_grace_period: 60s
    security_opt:
      - no-new-privileges:true
    cap_drop:
      - ALL
    environment:
      POSTGRES_USER: lbd
      POSTGRES_DB: lbd
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see deploy/env.example)}
    volumes:
      - pgdata:/var/lib/postgresql/data
    networks:
      - backend
    healthcheck:
      test: ["CMD", "lbd-healthcheck"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 60s

  redis:
    image: ${LBD_REDIS_IMAGE:-lbd-eval/redis:latest}
    restart: unless-stopped
    read_only: true
    tmpfs:
      - /tmp:size=1m,mode=1777
    security_opt:
      - no-new-privileges:true
    cap_drop:
      - ALL
    environment:
      REDIS_PASSWORD: ${REDIS_PASSWORD:?set REDIS_PASSWORD in .env (see deploy/env.example)}
    volumes:
      - redisdata:/data
    networks:
      - backend
    healthcheck:
      test: ["CMD", "lbd-healthcheck"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 30s

  # One-shot: brings the schema to the image's head revision, then exits 0. `docker compose up`
  # runs it before the api and the workers start (they wait for it to complete successfully).
  migrate:
    <<: *app
    restart: "no"
    command: ["admin", "migrate"]
    environment:
      <<: *app-env
    depends_on:
      postgres:
        condition: service_healthy

  api:
    <<: *app
    command: ["serve"]
    environment:
      <<: *app-env
      LBD_HOST: 0.0.0.0
      LBD_PORT: "8000"
      LBD_WORKERS: "0"
      LBD_CREATE_ORGANIZER: ${LBD_CREATE_ORGANIZER:-true}
    networks:
      - backend
      - frontend
    ports:
      - ${LBD_HTTP_BIND:-127.0.0.1}:${LBD_HTTP_PORT:-8000}:8000
    depends_on:
      migrate:
        condition: service_completed_successfully
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python3
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 60s

  # Scale with `docker compose up -d --scale worker=N`. Root inside the container (it holds the
  # Docker socket, which is root on the host anyway) with CAP_SYS_ADMIN, to mount each controller's
  # capped nosymfollow tmpfs under /run/lbd-sandbox; rshared propagation makes those mounts visible
  # to the host's engine. Workers share the host's pid namespace: the sandbox names the working
  # directories in the shared /run/lbd-sandbox by owner pid and reaps those whose owner is gone,
  # which is only sound when every worker sees the same pids. The host's cgroup tree (read-only)
  # gives the controllers' CPU time. Every worker (and every `lbd score robo` on the host) takes
  # the cores of its timed episodes from the lock files in the host's /run/lbd-cores, one episode
  # per core; SYS_NICE lets a job's harness process run before the controllers on its core.
  worker:
    <<: *app
    command: ["worker"]
    user: "0:0"
    pid: host
    cap_drop:
      - ALL
    cap_add:
      - SYS_ADMIN
      - CHOWN
      - DAC_OVERRIDE
      - FOWNER
      - SYS_NICE
    security_opt:
      - no-new-privileges:true
      - apparmor=unconfined
    stop_grace_period: 60s
    environment:
      <<: *app-env
      LBD_ROBO_JOBS: ${LBD_ROBO_JOBS:-1}
      TMPDIR: ${LBD_WORKER_TMP:-/var/lib/lbd-eval/worker-tmp}
    volumes:
      - blobs:/var/lib/lbd/data
      - *allowlist
      - type: bind
        source: /var/run/docker.sock
        target: /var/run/docker.sock
      # the sandbox's fixed root of controller working directories (DEFAULT_TMPFS_ROOT)
      - type: bind
        source: /run/lbd-sandbox
        target: /run/lbd-sandbox
        bind:
          propagation: rshared
          create_host_path: false
      - type: bind
        source: ${LBD_WORKER_TMP:-/var/lib/lbd-eval/worker-tmp}
        target: ${LBD_WORKER_TMP:-/var/lib/lbd-eval/worker-tmp}
        bind:
          create_host_path: false
      - type: bind
        source: /sys/fs/cgroup
        target: /sys/fs/cgroup
        read_only: true
      # the host-wide allocator of reserved cores (sandbox.cores.DEFAULT_LOCK_DIR)
      - type: bind
        source: /run/lbd-cores
        target: /run/lbd-cores
        bind:
          create_host_path: false
    # Healthy: THIS worker's process runs, its heartbeat row is fresh (it reaches the database),
    # its Celery consumer is connected and taking messages (or it is evaluating), and it reaches
    # the Docker engine it runs controllers on (`lbd worker --check`, docs/operations.md). A probe
    # costs about half a second of CPU, hence every 10 s; start-up (schema and engine checks,
    # broker connection) takes seconds, well inside start_period.
    healthcheck:
      test: ["CMD", "lbd", "worker", "--check"]
      interval: 10s
      timeout: 10s
      retries: 3
      start_period: 60s
    depends_on:
      migrate:
        condition: service_completed_successfully
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy

networks:
  # No route out: postgres, redis and the workers talk only to each other (and the engine, over
  # its unix socket). Only the api also joins `frontend`, for its published port.
  backend:
    internal: true
  frontend: {}

volumes:
  pgdata: {}
  redisdata: {}
  blobs: {}
