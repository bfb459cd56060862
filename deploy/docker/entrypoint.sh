#!/usr/bin/env bash
# Container entrypoint: refuse to run a Ray node or driver without the cluster's token, then exec.
#
# Every node and the driver must present the same token (RAY_AUTH_TOKEN, or a file named by
# RAY_AUTH_TOKEN_PATH). Opting out needs an explicit RAY_AUTH_MODE=disabled.
set -euo pipefail

mode="${RAY_AUTH_MODE:-token}"
export RAY_AUTH_MODE="$mode"
if [ "$mode" = "token" ]; then
  if [ -z "${RAY_AUTH_TOKEN:-}" ] && { [ -z "${RAY_AUTH_TOKEN_PATH:-}" ] || [ ! -s "${RAY_AUTH_TOKEN_PATH}" ]; }; then
    echo "slamuzero-entrypoint: RAY_AUTH_TOKEN is not set; generate one (openssl rand -hex 32) and give" \
         "the same value to every node and the driver (docker-compose reads it from .env)" >&2
    exit 64
  fi
  if [ -n "${RAY_AUTH_TOKEN:-}" ] && [ "${#RAY_AUTH_TOKEN}" -lt 32 ]; then
    echo "slamuzero-entrypoint: RAY_AUTH_TOKEN is shorter than 32 characters; use a random one" >&2
    exit 64
  fi
elif [ "$mode" = "disabled" ]; then
  echo "slamuzero-entrypoint: WARNING token auth is disabled; anyone who reaches the ports can run code" >&2
else
  echo "slamuzero-entrypoint: RAY_AUTH_MODE must be token or disabled, got '$mode'" >&2
  exit 64
fi
exec "$@"
