FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY voyageur voyageur
COPY shared shared
COPY server server
COPY onboard onboard
RUN pip install --no-cache-dir .
ENTRYPOINT ["voyageur"]
CMD ["demo"]
