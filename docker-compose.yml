# Distributed deployment: one Redis, one PostgreSQL, N API and M worker processes
# sharing the artifact volume.   docker compose up --scale worker=4
name: to2cad

x-to2cad-env: &to2cad-env
  TO2CAD_DATABASE_URL: postgresql+psycopg://to2cad:to2cad@postgres:5432/to2cad
  TO2CAD_BROKER_URL: redis://redis:6379/0
  TO2CAD_DATA_DIR: /data

services:
  redis:
    image: redis:7.0.15-bookworm
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes: ["redis-data:/data"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  postgres:
    image: postgres:15.10-bookworm
    environment:
      POSTGRES_USER: to2cad
      POSTGRES_PASSWORD: to2cad
      POSTGRES_DB: to2cad
    volumes: ["postgres-data:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U to2cad -d to2cad"]
      interval: 5s
      timeout: 3s
      retries: 20

  api:
    build: .
    image: to2cad:latest
    command: ["to2cad", "api", "--host", "0.0.0.0", "--port", "8000"]
    environment: *to2cad-env
    ports: ["8000:8000"]
    volumes: ["artifacts:/data"]
    depends_on:
      redis: { condition: service_healthy }
      postgres: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/readyz"]
      interval: 10s
      timeout: 5s
      retries: 12

  worker:
    image: to2cad:latest
    command: ["to2cad", "worker", "--concurrency", "1"]
    environment: *to2cad-env
    volumes: ["artifacts:/data"]
    stop_grace_period: 60s
    depends_on:
      redis: { condition: service_healthy }
      postgres: { condition: service_healthy }
      api: { condition: service_healthy }

volumes:
  redis-data:
  postgres-data:
  artifacts:
