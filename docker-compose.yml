# Production-like stack: PostgreSQL + the ReachAssist service (README, "Deploying with Docker
# Compose"). The embedded SQLite default (`make run`) needs none of this.
# Set SECRET_KEY (at least 32 random characters) in the environment or a .env file first.
services:
  db:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: reachassist
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-reachassist}
      POSTGRES_DB: reachassist
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U reachassist -d reachassist"]
      interval: 5s
      timeout: 3s
      retries: 12

  app:
    build: .
    restart: unless-stopped
    depends_on:
      db:
        condition: service_healthy
    environment:
      ENVIRONMENT: production
      SECRET_KEY: ${SECRET_KEY:?set SECRET_KEY (at least 32 random characters)}
      DATABASE_URL: postgresql+psycopg://reachassist:${POSTGRES_PASSWORD:-reachassist}@db:5432/reachassist
      DATA_DIR: /data
      METRICS_TOKEN: ${METRICS_TOKEN:-}
    volumes:
      - appdata:/data   # recordings (.rrd); the records themselves are in PostgreSQL
    ports:
      # the only port: the API, the dashboard and the live view (its viewer and data) are all here
      - "${BIND_ADDRESS:-127.0.0.1}:8000:8000"
    # `serve` applies the migrations before it answers
    command: ["reachassist", "serve", "--host", "0.0.0.0", "--port", "8000"]
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=3).status != 200)"
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 3

volumes:
  pgdata:
  appdata:
