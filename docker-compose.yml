# armforge on Redis + PostgreSQL: `API_KEY=... docker compose up --scale worker=3 --scale renderer=2`.
# The API is on http://localhost:8000; workers (designs and training jobs) and renderers (pictures)
# scale horizontally; `migrate` upgrades the schema and registers the shipped policies before any starts.
x-armforge: &armforge
  build: .
  image: armforge:latest
  environment:
    DATABASE_URL: postgresql+psycopg://armforge:armforge@postgres:5432/armforge
    REDIS_URL: redis://redis:6379/0
    API_KEY: ${API_KEY:?set API_KEY to the key that may submit training jobs and move aliases}
    DATA_DIR: /data
    MIGRATE_ON_START: "false"
  volumes:
    - artifacts:/data

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: armforge
      POSTGRES_PASSWORD: armforge
      POSTGRES_DB: armforge
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U armforge"]
      interval: 2s
      retries: 30

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 2s
      retries: 30

  migrate:
    <<: *armforge
    command: ["sh", "-c", "python -m app.cli migrate && python -m worker.register_defaults"]
    depends_on:
      postgres: {condition: service_healthy}
    restart: "no"

  api:
    <<: *armforge
    ports:
      - "8000:8000"
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:8000/healthz')"]
      interval: 5s

  worker:
    <<: *armforge
    command: ["celery", "-A", "worker.celery_app", "worker", "-Q", "designs,training",
              "--concurrency", "2", "--loglevel", "INFO"]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}

  # Pictures on their own workers with a quarter of the CPU weight, as `make run` does with
  # WORKER_NICE: a design's verified answer never waits behind a render of an earlier one.
  renderer:
    <<: *armforge
    command: ["celery", "-A", "worker.celery_app", "worker", "-Q", "renders",
              "--concurrency", "1", "--loglevel", "INFO"]
    cpu_shares: 256
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}

volumes:
  pgdata:
  artifacts:
