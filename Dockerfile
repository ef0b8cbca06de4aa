# armforge service image: the API, the worker and the migration step all run from it.
FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 DATA_DIR=/data
RUN apt-get update \
 && apt-get install -y --no-install-recommends libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /srv/armforge
COPY pyproject.toml README.md ./
COPY armforge ./armforge
COPY app ./app
COPY worker ./worker
RUN pip install --extra-index-url https://download.pytorch.org/whl/cpu -e .
COPY migrations ./migrations
COPY alembic.ini ./
COPY frontend ./frontend
COPY scripts ./scripts
RUN useradd --create-home --uid 10001 armforge && mkdir -p /data && chown armforge /data
USER armforge
EXPOSE 8000
CMD ["uvicorn", "--factory", "app.main:create_app", "--host", "0.0.0.0", "--port", "8000"]
