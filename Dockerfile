# The service's image: the package installed (not editable) with the migrations, SQL, demo
# data and docs it ships (service/resources.py). docker-compose.yml runs it beside a PostGIS +
# pgRouting database; `docker build -t iia-routes .` builds it alone. tests/test_install.py
# installs from the same COPY list as here, so what it proves holds for the image.
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY service service
COPY loaders loaders
COPY migrations migrations
COPY sql sql
COPY data data
COPY docs docs
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels \
    && useradd --create-home --uid 10001 iia
USER iia
WORKDIR /home/iia
ENV IIA_HOST=0.0.0.0 \
    IIA_PORT=8000 \
    PYTHONDONTWRITEBYTECODE=1
EXPOSE 8000
HEALTHCHECK --interval=5s --timeout=3s --start-period=300s \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/ready', timeout=2)"]
# Migrates, loads the demo terrains once (a no-op on later starts), and serves. Needs
# IIA_DATABASE_URL: without it `iia up` would try to start a local cluster.
CMD ["iia", "up", "--host", "0.0.0.0", "--port", "8000"]
