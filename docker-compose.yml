# Production-like stack: PostgreSQL + the ReachAssist service. The embedded SQLite default
# (`make run`) needs none of this. Set SECRET_KEY in the environment or a .env file first.
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: reachassist
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-reachassist}
      POSTGRES_DB: reachassist
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U reachassist -d reachassist"]
      interval: 5s
      retries: 12

  app:
    build: .
    depends_on:
      db:
        condition: service_healthy
    environment:
      ENVIRONMENT: production
      SECRET_KEY: ${SECRET_KEY:?set SECRET_KEY (at least 32 random characters)}
      DATABASE_URL: postgresql+psycopg://reachassist:${POSTGRES_PASSWORD:-reachassist}@db:5432/reachassist
      DATA_DIR: /data
    volumes:
      - appdata:/data
    ports:
      - "127.0.0.1:8000:8000"
    command: ["reachassist", "serve", "--host", "0.0.0.0", "--port", "8000"]

volumes:
  pgdata:
  appdata:
