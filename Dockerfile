# The dashboard, built with the same Node major as the development machines (20).
FROM node:20-slim AS dashboard
WORKDIR /frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

# The compiled 1 kHz loop (backend/native.py): mypyc needs a C compiler and Python's headers,
# which the full image has; the runtime image gets only the built extensions.
FROM python:3.11 AS native
ENV UV_PYTHON_DOWNLOADS=never
RUN pip install --no-cache-dir uv
WORKDIR /app
COPY pyproject.toml uv.lock README.md ./
RUN uv sync --frozen --no-default-groups --group native --no-install-project
COPY backend backend
COPY scripts/build_native.py scripts/build_native.py
RUN uv sync --frozen --no-default-groups --group native && .venv/bin/python scripts/build_native.py

FROM python:3.11-slim
ENV UV_PYTHON_DOWNLOADS=never UV_COMPILE_BYTECODE=1 PATH=/app/.venv/bin:$PATH \
    FRONTEND_DIST=/app/frontend/dist
# pg_dump and pg_restore for `reachassist backup` / `restore` on PostgreSQL (docs/operations.md:
# the client's major version must be at least the server's)
RUN apt-get update && apt-get install -y --no-install-recommends postgresql-client \
    && rm -rf /var/lib/apt/lists/*
RUN pip install --no-cache-dir uv
WORKDIR /app
COPY pyproject.toml uv.lock README.md ./
RUN uv sync --frozen --no-default-groups --no-install-project
COPY backend backend
COPY migrations migrations
COPY alembic.ini ./
RUN uv sync --frozen --no-default-groups --compile-bytecode
COPY --from=dashboard /frontend/dist frontend/dist
# loaded only if made from these very sources (the manifest's SHA-256), else the loop runs as Python
COPY --from=native /app/build/native build/native
# an unprivileged user owns the data volume
RUN useradd --system --uid 10001 reachassist && mkdir -p /data && chown reachassist /data
USER reachassist
EXPOSE 8000 9090 9876-9883
CMD ["reachassist", "serve", "--host", "0.0.0.0", "--port", "8000"]
