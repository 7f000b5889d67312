# The lbd-eval application image (api, worker, migrate) for hosts that reach a container registry
# and PyPI. Same layout and contract as the offline build (deploy/offline/app.sh): the pinned
# wheels of requirements/runtime.txt (the runtime lock, hashes required), lbd-eval under /opt/lbd-eval
# with the bundles beside its packages, user lbd (10001), entry point `lbd`.
# Build from the repository root:
#   docker compose -f docker-compose.yml -f deploy/compose.registry.yml build
# (Our own machines reach no registry: this file is syntax-checked by tests/deploy, not built.)
FROM python:3.11-slim-bookworm

ENV LANG=C.UTF-8 \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    HOME=/var/lib/lbd \
    LBD_DATA_DIR=/var/lib/lbd/data

# tzdata: Celery needs the zoneinfo database; util-linux's mount is in the base image already
RUN apt-get update \
    && apt-get install -y --no-install-recommends tzdata \
    && rm -rf /var/lib/apt/lists/*

COPY requirements/runtime.txt /tmp/requirements-runtime.txt
RUN pip install --no-deps --require-hashes -r /tmp/requirements-runtime.txt && rm /tmp/requirements-runtime.txt

COPY pyproject.toml README.md /src/
COPY simulators /src/simulators
COPY sandbox /src/sandbox
COPY leaderboard /src/leaderboard
COPY server /src/server
COPY migrations /src/migrations
COPY bundles /src/bundles
RUN pip install --no-deps --target /opt/lbd-eval /src \
    && cp -a /src/bundles /opt/lbd-eval/bundles \
    && mv /opt/lbd-eval/bin/lbd /usr/local/bin/lbd \
    && rm -rf /opt/lbd-eval/bin /src \
    && echo /opt/lbd-eval > "$(python3 -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/lbd-eval.pth" \
    && python3 -m compileall -q /opt/lbd-eval \
    && groupadd --gid 10001 lbd \
    && useradd --uid 10001 --gid 10001 --home-dir /var/lib/lbd --shell /usr/sbin/nologin lbd \
    && mkdir -p /var/lib/lbd/data \
    && chown -R 10001:10001 /var/lib/lbd \
    && chmod 0750 /var/lib/lbd/data \
    && python3 -c "import zoneinfo, server.cli.main, simulators.bundle as b; zoneinfo.ZoneInfo('UTC'); b.load_bundle(b.default_bundle_path())"

USER 10001:10001
WORKDIR /var/lib/lbd
EXPOSE 8000
ENTRYPOINT ["/usr/local/bin/lbd"]
CMD ["--help"]
