# satcompass on a shelter PC: slim Python, the same hash-locked dependencies as `make venv`.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /opt/satcompass

COPY requirements/main.lock requirements/main.lock
RUN pip install --require-hashes -r requirements/main.lock

COPY pyproject.toml README.md ./
COPY app app
COPY templates templates
COPY static static
RUN pip install --no-deps .

# A non-root user that may open serial ports (dialout) and owns the database volume.
RUN useradd --system --uid 10001 --create-home --home-dir /home/satcompass --groups dialout satcompass \
    && mkdir -p /var/lib/satcompass \
    && chown 10001:10001 /var/lib/satcompass
USER 10001
VOLUME ["/var/lib/satcompass"]

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/v1/healthz', timeout=4).status == 200 else 1)"]

ENTRYPOINT ["satcompass"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000", "--db", "/var/lib/satcompass/satcompass.db", "--config", "/etc/satcompass/satcompass.toml"]
