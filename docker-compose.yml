# A deployment of the mission server: API and local job workers, jobs also on a Dask cluster,
# PostgreSQL/PostGIS, and the Zenoh router through which boats send their state. Docker does not run on the development machines; tests/test_compose.py
# checks that every VOYAGEUR_* setting named here is one the server reads, and that the
# addresses point at services defined here.
services:
  server:
    build: .
    image: voyageur:latest
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      VOYAGEUR_DATABASE_URL: postgresql+psycopg://voyageur:voyageur@postgres:5432/voyageur
      VOYAGEUR_DATA_DIR: /data
      VOYAGEUR_WORKERS: "4"
      VOYAGEUR_PUBLIC_READ: "false"
      VOYAGEUR_DASK_SCHEDULER: tcp://dask-scheduler:8786
      VOYAGEUR_ZENOH_CONNECT: '["tcp/zenoh:7447"]'
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - data:/data
    depends_on:
      - postgres
      - dask-scheduler
      - zenoh
  zenoh:
    # The Zenoh router the boats and the field laptop join (over Wi-Fi: TLS in the field).
    image: eclipse/zenoh:1.10.2
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "127.0.0.1:7447:7447"
  dask-scheduler:
    image: voyageur:latest
    entrypoint: ["dask", "scheduler", "--port", "8786"]
  dask-worker:
    image: voyageur:latest
    entrypoint: ["dask", "worker", "tcp://dask-scheduler:8786", "--nthreads", "1"]
    volumes:
      - data:/data
    depends_on:
      - dask-scheduler
  postgres:
    image: postgis/postgis:15-3.4
    environment:
      POSTGRES_USER: voyageur
      POSTGRES_PASSWORD: voyageur
      POSTGRES_DB: voyageur
    volumes:
      - pgdata:/var/lib/postgresql/data
volumes:
  data:
  pgdata:
