FROM python:3.11-slim
# Node for the web map's packages (Leaflet, Chart.js: `npm ci`, no CDN at run time).
RUN apt-get update \
 && apt-get install -y --no-install-recommends nodejs npm \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --create-home --uid 10001 voyageur \
 && mkdir /data && chown voyageur /data
WORKDIR /app
COPY . /app
# torch from PyTorch's CPU index, explicitly: the default index resolves a multi-GB CUDA
# build. Editable install: the server runs its Alembic migrations from /app/migrations.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
 && pip install --no-cache-dir -e . \
 && npm --prefix web ci --no-audit --no-fund \
 && chown -R voyageur /app/web
USER voyageur
ENV VOYAGEUR_DATA_DIR=/data
EXPOSE 8000 7447
ENTRYPOINT ["voyageur"]
CMD ["serve", "--host", "0.0.0.0"]
