#!/bin/sh
# Healthy = redis answers PING with the stack's password (passed by environment, not argv).
set -eu
REDISCLI_AUTH=$REDIS_PASSWORD
export REDISCLI_AUTH
[ "$(redis-cli -h 127.0.0.1 -p 6379 ping)" = PONG ]
