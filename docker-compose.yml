# Distributed deployment: one Redis, one PostgreSQL, one S3-compatible object store
# (MinIO) for inputs and artifacts, N API and M worker processes that share no files
# (each has its own data folder for upload staging).   docker compose up --scale worker=4
# Downloads are streamed by the API; to hand clients presigned MinIO URLs instead, set
# TO2CAD_S3_PRESIGN_DOWNLOADS=true and TO2CAD_S3_PUBLIC_ENDPOINT_URL to the address at
# which clients reach MinIO (http://localhost:9000 with the port published below).
name: to2cad

x-to2cad-env: &to2cad-env
  TO2CAD_DATABASE_URL: postgresql+psycopg://to2cad:to2cad@postgres:5432/to2cad
  TO2CAD_BROKER_URL: redis://redis:6379/0
  TO2CAD_DATA_DIR: /data
  TO2CAD_STORAGE_URL: s3://to2cad/jobs
  TO2CAD_S3_ENDPOINT_URL: http://minio:9000
  TO2CAD_S3_ACCESS_KEY_ID: to2cad
  TO2CAD_S3_SECRET_ACCESS_KEY: to2cad-minio-secret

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

  minio:
    image: minio/minio:RELEASE.2025-04-22T22-12-26Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: to2cad
      MINIO_ROOT_PASSWORD: to2cad-minio-secret
    ports: ["9000:9000", "9001:9001"]
    volumes: ["minio-data:/data"]
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 3s
      retries: 20

  minio-bucket:  # creates the bucket once, then exits
    image: minio/mc:RELEASE.2025-04-16T18-13-26Z
    depends_on:
      minio: { condition: service_healthy }
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set store http://minio:9000 to2cad to2cad-minio-secret
        && mc mb --ignore-existing store/to2cad

  api:
    build: .
    image: to2cad:latest
    command: ["to2cad", "api", "--host", "0.0.0.0", "--port", "8000"]
    environment: *to2cad-env
    ports: ["8000:8000"]
    volumes: ["api-data:/data"]
    depends_on:
      redis: { condition: service_healthy }
      postgres: { condition: service_healthy }
      minio-bucket: { condition: service_completed_successfully }
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/readyz"]
      interval: 10s
      timeout: 5s
      retries: 12

  worker:
    image: to2cad:latest
    command: ["to2cad", "worker", "--concurrency", "1"]
    environment: *to2cad-env
    tmpfs: ["/data"]  # nothing a worker keeps: inputs and artifacts are in MinIO
    stop_grace_period: 60s
    depends_on:
      redis: { condition: service_healthy }
      postgres: { condition: service_healthy }
      api: { condition: service_healthy }

volumes:
  redis-data:
  postgres-data:
  minio-data:
  api-data:
