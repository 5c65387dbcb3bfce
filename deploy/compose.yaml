# The distributed topology on one workstation: a replay server, the learner, two actors,
# TensorBoard on the run volume and Prometheus scraping every metrics endpoint.
#   docker compose -f deploy/compose.yaml up -d --build     (compose v2)
#   docker-compose -f deploy/compose.yaml up -d --build     (Debian's docker-compose 1.29)
# The project name comes from deploy/.env (`-p NAME` overrides it). The same processes run
# without Docker as `buoy cluster local --actors 2`. Ports are published on 127.0.0.1 only.
#
# Variables (all optional): BUOY_IMAGE (the image to run, default buoy:latest),
# BUOY_MAX_ENV_STEPS (the learner's environment-step budget, default 400000),
# BUOY_TENSORBOARD_PORT (6006), BUOY_PROMETHEUS_PORT (9090).
#
# Restarts: a process that crashes (a non-zero exit, a kill) is restarted; a learner that has
# spent its budget exits 0, tells the actors to stop (they exit 0 too) and nothing restarts.
# The replay server is always brought back unless stopped by hand; it restores its checkpoint.

x-buoy: &buoy
  image: ${BUOY_IMAGE:-buoy:latest}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  environment:
    BUOY_CONFIG: /config/buoy.toml
    RUST_LOG: info
  volumes:
    - ./config:/config:ro
  restart: on-failure
  stop_grace_period: 30s

services:
  replay:
    <<: *buoy
    command: ["replay", "--listen", "0.0.0.0:50051", "--metrics-listen", "0.0.0.0:9100", "--checkpoint-dir", "/data/replay", "--restore-if-present"]
    restart: unless-stopped
    volumes:
      - ./config:/config:ro
      - replay-data:/data
    healthcheck:
      test: ["CMD", "buoy", "health", "--target", "http://127.0.0.1:50051"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 10s

  learner:
    <<: *buoy
    command: ["learner", "--listen", "0.0.0.0:50061", "--metrics-listen", "0.0.0.0:9101", "--replay", "http://replay:50051", "--run-dir", "/data/runs/learner", "--auto-resume", "--max-env-steps", "${BUOY_MAX_ENV_STEPS:-400000}"]
    volumes:
      - ./config:/config:ro
      - runs:/data/runs
    depends_on:
      replay:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "buoy", "health", "--target", "http://127.0.0.1:50061"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 10s

  actor-0:
    <<: *buoy
    command: ["actor", "--actor-id", "0", "--seed", "1", "--replay", "http://replay:50051", "--learner", "http://learner:50061"]
    depends_on:
      learner:
        condition: service_healthy

  actor-1:
    <<: *buoy
    command: ["actor", "--actor-id", "1", "--seed", "2", "--replay", "http://replay:50051", "--learner", "http://learner:50061"]
    depends_on:
      learner:
        condition: service_healthy

  tensorboard:
    image: tensorflow/tensorflow:2.15.0
    command: ["tensorboard", "--logdir", "/runs", "--bind_all", "--port", "6006"]
    restart: unless-stopped
    volumes:
      - runs:/runs:ro
    ports:
      - "127.0.0.1:${BUOY_TENSORBOARD_PORT:-6006}:6006"

  prometheus:
    image: prom/prometheus:v2.53.0
    command: ["--config.file=/etc/prometheus/prometheus.yml"]
    restart: unless-stopped
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "127.0.0.1:${BUOY_PROMETHEUS_PORT:-9090}:9090"
    depends_on:
      - replay
      - learner

volumes:
  replay-data:
  runs:
