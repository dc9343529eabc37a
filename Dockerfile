FROM python:3.11-slim
WORKDIR /app
COPY . /app
# Editable install: the server runs its Alembic migrations from /app/migrations.
RUN pip install --no-cache-dir -e .
ENTRYPOINT ["voyageur"]
CMD ["serve", "--host", "0.0.0.0"]
