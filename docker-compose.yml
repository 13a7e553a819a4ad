# The service on one host: API, CPU worker, optional GPU worker (profile "gpu"), Redis with AOF
# persistence, PostgreSQL with a volume, and the artifact volume shared by api and workers.
#   docker compose up -d                  # api on http://localhost:8000, cpu worker
#   docker compose --profile gpu up -d    # plus the GPU worker for MoSDS guidance
#   docker compose exec api sketch2motion keys create frontend

x-app: &app
  image: sketch2motion:latest
  build:
    context: .
  environment: &app-env
    S2M_DATABASE_URL: postgresql+psycopg://sketch2motion:sketch2motion@postgres:5432/sketch2motion
    S2M_BROKER_URL: redis://redis:6379/0
    S2M_ARTIFACT_ROOT: /data/artifacts
  volumes:
    - artifacts:/data/artifacts
  depends_on:
    postgres:
      condition: service_healthy
    redis:
      condition: service_healthy
  restart: unless-stopped

services:
  api:
    <<: *app
    command: ["sketch2motion", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *app-env
      S2M_ROLE: api
    ports:
      - "8000:8000"

  worker:
    <<: *app
    command: ["sketch2motion", "worker", "--queues", "cpu", "--concurrency", "2"]
    environment:
      <<: *app-env
      S2M_ROLE: worker
    # A warm shutdown lets running stages finish; past this, they are redelivered elsewhere.
    stop_grace_period: 5m

  worker-gpu:
    <<: *app
    profiles: ["gpu"]
    image: sketch2motion:cuda
    build:
      context: .
      args:
        TORCH_INDEX_URL: https://download.pytorch.org/whl/cu128
        EXTRAS: diffusion
    command: ["sketch2motion", "worker", "--queues", "gpu", "--concurrency", "1"]
    environment:
      <<: *app-env
      S2M_ROLE: worker
      S2M_T2V_MODEL_DIR: /models/t2v
    volumes:
      - artifacts:/data/artifacts
      - ${S2M_MODELS_DIR:-./models}:/models:ro
    stop_grace_period: 5m
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: sketch2motion
      POSTGRES_PASSWORD: sketch2motion
      POSTGRES_DB: sketch2motion
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U sketch2motion -d sketch2motion"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

volumes:
  artifacts:
  redis-data:
  postgres-data:
