# FlowRoute on one Docker host: PostgreSQL, a Ray head, migrations as an explicit one-shot
# step, the API, N training workers (each a Ray node) and the viewer.
#
#   export RAY_AUTH_TOKEN=$(openssl rand -hex 32)   # one secret for every Ray node
#   docker compose -f docker/compose.yaml up -d --build --scale worker=3
#   docker compose -f docker/compose.yaml --profile gpu up -d worker-gpu     # NVIDIA hosts
#
# Ports are published on 127.0.0.1 only; put a TLS proxy in front to expose them. See
# docs/production.md for the variables.
name: flowroute

x-database-url: &database-url postgresql+psycopg://flowroute:${POSTGRES_PASSWORD:-flowroute}@postgres:5432/flowroute

x-flowroute: &flowroute-env
  DATABASE_URL: *database-url
  FLOWROUTE_DEMO_FIELD: ${FLOWROUTE_DEMO_FIELD:-true}
  FLOWROUTE_DEMO_JOB: ${FLOWROUTE_DEMO_JOB:-false}
  FLOWROUTE_MAX_EPISODES: ${FLOWROUTE_MAX_EPISODES:-200000}
  FLOWROUTE_MAX_ATTEMPTS: ${FLOWROUTE_MAX_ATTEMPTS:-3}
  FLOWROUTE_STALE_SECONDS: ${FLOWROUTE_STALE_SECONDS:-30}

# Ray 2.61 authenticates every node with one shared token (`ray start` refuses to run without
# it): the head and every worker get RAY_AUTH_TOKEN, which must be set (openssl rand -hex 32).
x-ray-token: &ray-token ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN to one secret for the Ray head and every worker, e.g. openssl rand -hex 32}

x-worker: &worker
  image: flowroute-worker:${FLOWROUTE_TAG:-latest}
  command: ["flowroute", "worker"]
  environment:
    <<: *flowroute-env
    RAY_HEAD: ray-head:6379
    RAY_ADDRESS: auto
    RAY_AUTH_TOKEN: *ray-token
    RAY_NODE_CPUS: ${WORKER_CPUS:-2}
    FLOWROUTE_WORKER_SLOTS: ${WORKER_SLOTS:-2}
  shm_size: 1gb
  stop_grace_period: 30s
  restart: unless-stopped
  depends_on:
    migrate:
      condition: service_completed_successfully
    ray-head:
      condition: service_healthy

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: flowroute
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-flowroute}
      POSTGRES_DB: flowroute
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U flowroute -d flowroute"]
      interval: 2s
      timeout: 5s
      retries: 30
      start_period: 5s
    restart: unless-stopped

  ray-head:
    image: flowroute-worker:${FLOWROUTE_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile.worker
    # No CPUs on the head: training runs on the worker nodes, so --scale worker=N adds capacity.
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=0", "--include-dashboard=false", "--disable-usage-stats", "--block"]
    environment:
      RAY_AUTH_TOKEN: *ray-token
    shm_size: 1gb
    healthcheck:
      test: ["CMD", "ray", "health-check", "--address", "127.0.0.1:6379"]
      interval: 5s
      timeout: 10s
      retries: 20
      start_period: 10s
    restart: unless-stopped

  migrate:
    image: flowroute-api:${FLOWROUTE_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile.api
    command: ["flowroute", "db", "upgrade"]
    environment:
      DATABASE_URL: *database-url
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    image: flowroute-api:${FLOWROUTE_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile.api
    command: ["flowroute", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *flowroute-env
      FLOWROUTE_EMBEDDED_WORKER: "false"
      FLOWROUTE_VIEWER: "false"  # the viewer is its own service
      FLOWROUTE_API_KEYS: ${FLOWROUTE_API_KEYS:-}
    ports:
      - "127.0.0.1:${API_PORT:-8000}:8000"
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 30s
    stop_grace_period: 30s
    restart: unless-stopped

  worker:
    <<: *worker
    build:
      context: ..
      dockerfile: docker/Dockerfile.worker

  worker-gpu:
    <<: *worker
    image: flowroute-worker-cuda:${FLOWROUTE_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile.worker-cuda
    profiles: ["gpu"]
    environment:
      <<: *flowroute-env
      RAY_HEAD: ray-head:6379
      RAY_ADDRESS: auto
      RAY_AUTH_TOKEN: *ray-token
      RAY_NODE_CPUS: ${WORKER_CPUS:-2}
      RAY_NODE_GPUS: ${WORKER_GPUS:-1}
      FLOWROUTE_WORKER_SLOTS: ${WORKER_SLOTS:-2}
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: ${WORKER_GPUS:-1}
              capabilities: [gpu]

  viewer:
    image: flowroute-viewer:${FLOWROUTE_TAG:-latest}
    build:
      context: ..
      dockerfile: docker/Dockerfile.viewer
    environment:
      FLOWROUTE_API: http://api:8000
    ports:
      - "127.0.0.1:${VIEWER_PORT:-8080}:8080"
    depends_on:
      api:
        condition: service_healthy
    restart: unless-stopped

volumes:
  pgdata:
