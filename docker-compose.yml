# A deployment sketch: the planner image and the PostgreSQL the mission server will use.
# `docker compose run --rm planner plan solve /data/lake.json` solves an instance in ./data.
services:
  planner:
    build: .
    image: voyageur:latest
    volumes:
      - ./data:/data
    command: ["demo", "--out-dir", "/data/demo"]
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: voyageur
      POSTGRES_PASSWORD: voyageur
      POSTGRES_DB: voyageur
    ports:
      - "127.0.0.1:5432:5432"
    volumes:
      - pgdata:/var/lib/postgresql/data
volumes:
  pgdata:
