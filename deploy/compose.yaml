# A coordinator with its database on a named volume, a one-shot job that creates the
# ready-made study, and N workers, on the project's private network.
#
#   cp deploy/skate.env.example deploy/skate.env        # then set the two tokens
#   docker-compose -f deploy/compose.yaml up -d --build --scale worker=4
#   docker-compose -f deploy/compose.yaml logs -f worker
#   coordinator leaderboard 1 --url http://127.0.0.1:8080
#   docker-compose -f deploy/compose.yaml down          # keeps the volume (add -v to drop it)
#
# On a machine without a registry, build the base of the build stage first:
#   deploy/builder/make-image.sh && export SKATE_BUILDER_IMAGE=skate-builder:bookworm
# Works with docker-compose v1.29+ and `docker compose` v2.
services:
  coordinator:
    image: ${SKATE_IMAGE:-skate:local}
    build:
      context: ..
      dockerfile: Dockerfile
      args:
        BUILDER_IMAGE: ${SKATE_BUILDER_IMAGE:-rust:1.95-bookworm}
    command: ["serve", "--db", "/data/coordinator.db", "--bind", "0.0.0.0:8080"]
    env_file: ${SKATE_ENV_FILE:-skate.env}
    volumes:
      - skate-data:/data
    ports:
      - "${SKATE_PORT:-8080}:8080"
    restart: unless-stopped
    stop_grace_period: 20s
    healthcheck:
      test: ["CMD", "/usr/local/bin/coordinator", "health"]
      interval: 3s
      timeout: 3s
      retries: 10
      start_period: 5s

  # Creates the study of SKATE_STUDY once; a no-op on later starts (--if-absent).
  init:
    image: ${SKATE_IMAGE:-skate:local}
    command:
      - create
      - /etc/skate/configs/${SKATE_STUDY:-study-compose.toml}
      - --if-absent
      - --url
      - http://coordinator:8080
    env_file: ${SKATE_ENV_FILE:-skate.env}
    depends_on:
      coordinator:
        condition: service_healthy
    restart: on-failure
    healthcheck:
      disable: true

  worker:
    image: ${SKATE_IMAGE:-skate:local}
    entrypoint: ["/usr/local/bin/worker"]
    command:
      - --url
      - http://coordinator:8080
      - --threads
      - "${SKATE_WORKER_THREADS:-1}"
      - --work-dir
      - /tmp/worker-runs
    env_file: ${SKATE_ENV_FILE:-skate.env}
    depends_on:
      coordinator:
        condition: service_healthy
    restart: unless-stopped
    # SIGTERM makes a worker hand its lease back; give it time to say so.
    stop_grace_period: 30s
    healthcheck:
      disable: true

volumes:
  skate-data:
