# A shore deployment of the mission server: API and job workers, jobs also on a Dask cluster,
# PostgreSQL/PostGIS. Boats join the server's Zenoh endpoint over mutual TLS with the keys of
# `voyageur onboard keys` (the boat's CA; the server's own key pair as role `server`).
#
# Before `docker compose up`:
#   mkdir -p secrets && openssl rand -hex 24 > secrets/db_password.txt
#   voyageur onboard keys --out-dir boat-keys --host <this host's address on the boats' Wi-Fi>
#
# Docker does not run on the development machines; tests/test_compose.py checks this file
# (settings the server reads, health checks, secrets, TLS, non-root images).
x-voyageur: &voyageur
  build: {context: ., target: server}
  image: voyageur:local
  restart: unless-stopped
  volumes:
    - data:/data

services:
  server:
    <<: *voyageur
    command: ["server", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      VOYAGEUR_DATABASE_URL: postgresql+psycopg://voyageur@postgres:5432/voyageur
      VOYAGEUR_DATABASE_PASSWORD_FILE: /run/secrets/db_password
      VOYAGEUR_DATA_DIR: /data
      VOYAGEUR_WORKERS: "4"
      VOYAGEUR_PUBLIC_READ: "false"
      VOYAGEUR_DASK_SCHEDULER: tcp://dask-scheduler:8786
      # Boats reach the server over the field Wi-Fi: every interface, TLS only.
      VOYAGEUR_ZENOH_LISTEN: '["tls/0.0.0.0:7447"]'
      VOYAGEUR_ZENOH_TLS_DIR: /keys
    secrets: [db_password]
    ports:
      - "127.0.0.1:8000:8000"  # the API and web map: behind the host's TLS proxy
      - "7447:7447"  # Zenoh over mutual TLS, for the boats
    volumes:
      - data:/data
      - ./boat-keys:/keys:ro
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s
    depends_on:
      postgres:
        condition: service_healthy
      dask-scheduler:
        condition: service_healthy

  dask-scheduler:
    <<: *voyageur
    entrypoint: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8787/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5

  dask-worker:
    <<: *voyageur
    entrypoint: ["dask", "worker", "tcp://dask-scheduler:8786", "--nthreads", "1", "--dashboard-address", ":8789"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8789/health', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
    depends_on:
      dask-scheduler:
        condition: service_healthy

  postgres:
    # The official image's entrypoint initialises the volume as root, then runs PostgreSQL
    # as its own unprivileged `postgres` user.
    image: postgis/postgis:15-3.4
    restart: unless-stopped
    environment:
      POSTGRES_USER: voyageur
      POSTGRES_PASSWORD_FILE: /run/secrets/db_password
      POSTGRES_DB: voyageur
    secrets: [db_password]
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "voyageur", "-d", "voyageur"]
      interval: 5s
      timeout: 5s
      retries: 10

secrets:
  db_password:
    file: ./secrets/db_password.txt

volumes:
  data:
  pgdata:
