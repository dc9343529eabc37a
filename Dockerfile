# Two images from one tree (Docker does not run on the development machines;
# tests/test_compose.py checks this file against pyproject's extras):
#   docker build --target server -t voyageur:server .   the mission server: no torch, no OpenCV
#   docker build --target boat -t voyageur:boat .       a boat computer: no FastAPI, no Dask
FROM python:3.11-slim AS base
# The planner's search core (shared/planning/_core.pyx) is compiled at install: a C++ compiler.
RUN apt-get update \
 && apt-get install -y --no-install-recommends g++ \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --create-home --uid 10001 voyageur \
 && mkdir /data && chown voyageur /data
WORKDIR /app
COPY . /app
ENV VOYAGEUR_DATA_DIR=/data

FROM base AS boat
# The Jetson's and the Atom's processes: executor, local stack, perception on onnxruntime.
RUN pip install --no-cache-dir -e '.[boat]'
USER voyageur
EXPOSE 7447
ENTRYPOINT ["voyageur", "onboard"]
CMD ["--help"]

FROM base AS server
# Node for the web map's packages (Leaflet, Chart.js: `npm ci`, no CDN at run time).
# Editable install: the server runs its Alembic migrations from /app/migrations.
RUN apt-get update \
 && apt-get install -y --no-install-recommends nodejs npm \
 && rm -rf /var/lib/apt/lists/* \
 && pip install --no-cache-dir -e '.[server]' \
 && npm --prefix web ci --no-audit --no-fund \
 && chown -R voyageur /app/web
USER voyageur
EXPOSE 8000 7447
ENTRYPOINT ["voyageur"]
CMD ["server", "serve", "--host", "0.0.0.0"]
