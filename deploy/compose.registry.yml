# Override for hosts that reach a container registry and PyPI: build the images from
# deploy/registry/*.Dockerfile (on top of the official python, postgres and redis images) instead
# of using the offline builds of `lbd images build`. Same image names, same contracts.
#   docker compose -f docker-compose.yml -f deploy/compose.registry.yml build
#   docker compose -f docker-compose.yml -f deploy/compose.registry.yml up -d
x-app-build: &app-build
  context: .
  dockerfile: deploy/registry/app.Dockerfile

services:
  migrate:
    build: *app-build
  api:
    build: *app-build
  worker:
    build: *app-build
  postgres:
    build:
      context: .
      dockerfile: deploy/registry/postgres.Dockerfile
  redis:
    build:
      context: .
      dockerfile: deploy/registry/redis.Dockerfile
