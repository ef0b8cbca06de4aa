#!/usr/bin/env bash
# Starts armforge on this machine (`make run`): migrations, the shipped policies, one Celery worker
# and uvicorn on http://127.0.0.1:8000. Embedded by default (SQLite + a filesystem broker in var/);
# with DATABASE_URL and REDIS_URL set, the same command uses PostgreSQL and Redis.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export DATA_DIR=${DATA_DIR:-var}
mkdir -p "$DATA_DIR"
if [ -z "${API_KEY:-}" ]; then
  if [ ! -s "$DATA_DIR/api-key" ]; then
    (umask 077; "$PY" -c 'from app.core.security import new_key; print(new_key())' > "$DATA_DIR/api-key")
  fi
  API_KEY=$(cat "$DATA_DIR/api-key")
  export API_KEY
fi
"$PY" -m app.cli migrate
"$PY" -m worker.register_defaults
# Two workers: designs + training, and pictures on their own, so a design never waits behind a render.
# Each runs in its own session: Ctrl-C reaches only this script, whose trap stops each worker's
# parent (signalling the pool children directly can leave billiard's queue lock held at shutdown).
setsid "$PY" -m celery -A worker.celery_app worker -Q designs,training --concurrency "${WORKER_CONCURRENCY:-2}" \
  --loglevel "${LOG_LEVEL:-INFO}" -n "designs@%h" &
designs=$!
# Pictures run at a lower CPU priority: on a small machine the verified design (the answer) comes
# first and its picture follows, instead of every design waiting behind ~0.3 s of rendering.
# WORKER_NICE lowers the worker's session too (worker/celery_app.py: plain `nice` does not reach
# across sessions under Linux's autogroup scheduling).
WORKER_NICE="${RENDER_NICE:-10}" setsid "$PY" -m celery -A worker.celery_app worker -Q renders \
  --concurrency "${RENDER_CONCURRENCY:-1}" \
  --loglevel "${LOG_LEVEL:-INFO}" -n "renders@%h" &
renders=$!
echo "armforge: http://${HOST:-127.0.0.1}:${PORT:-8000}/ (API docs at /docs); API key in $DATA_DIR/api-key"
"$PY" -m uvicorn --factory app.main:create_app --host "${HOST:-127.0.0.1}" --port "${PORT:-8000}" \
  --log-level "$(echo "${LOG_LEVEL:-INFO}" | tr '[:upper:]' '[:lower:]')" &
api=$!
# uvicorn runs in the background and the script waits for it, so a TERM sent to this script alone
# (kill PID) is handled at once rather than after uvicorn exits, and stops all three processes.
trap 'kill -TERM "$api" "$designs" "$renders" 2>/dev/null; wait "$api" "$designs" "$renders" 2>/dev/null' EXIT
trap 'exit 0' INT TERM
wait "$api"
