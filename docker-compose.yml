# For users who have Docker: a PostGIS + pgRouting database and the service, configured by
# the same IIA_* variables as everything else. `docker compose up`, then
# `curl localhost:8000/ready`. The service's image is built from the Dockerfile (`docker compose
# build` after a change of the code); it loads the demo terrains (data/) on first start.
services:
  db:
    image: pgrouting/pgrouting:15-3.3-3.4  # PostgreSQL 15, PostGIS 3.3, pgRouting 3.4
    environment:
      POSTGRES_USER: iia
      POSTGRES_PASSWORD: ${IIA_DB_PASSWORD:-iia}
      POSTGRES_DB: iia
    ports: ["127.0.0.1:5432:5432"]
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U iia -d iia"]
      interval: 2s
      retries: 30
  service:
    build: .  # the Dockerfile: the package installed in the image, not at every start
    image: iia-routes:latest
    environment:
      IIA_DATABASE_URL: postgresql://iia:${IIA_DB_PASSWORD:-iia}@db:5432/iia
      IIA_API_KEY: ${IIA_API_KEY:-}
      IIA_HOST: 0.0.0.0
      IIA_PORT: "8000"
    ports: ["127.0.0.1:8000:8000"]
    depends_on:
      db: {condition: service_healthy}
volumes:
  pgdata: {}
