# The distributed topology on one workstation: a replay server, the learner, two actors,
# TensorBoard on the run volume and Prometheus scraping every metrics endpoint.
#   docker compose -f deploy/compose.yaml up --build
# The same processes run without Docker as `buoy cluster local --actors 2`.
name: buoy

x-buoy: &buoy
  image: buoy:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  environment:
    BUOY_CONFIG: /config/buoy.toml
    RUST_LOG: info
  volumes:
    - ./config:/config:ro
  restart: unless-stopped
  stop_grace_period: 30s

services:
  replay:
    <<: *buoy
    command: ["replay", "--listen", "0.0.0.0:50051", "--metrics-listen", "0.0.0.0:9100", "--checkpoint-dir", "/data/replay", "--restore"]
    volumes:
      - ./config:/config:ro
      - replay-data:/data
    healthcheck:
      test: ["CMD", "buoy", "health", "--target", "http://127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s

  learner:
    <<: *buoy
    command: ["learner", "--listen", "0.0.0.0:50061", "--metrics-listen", "0.0.0.0:9101", "--replay", "http://replay:50051", "--run-dir", "/data/runs/learner", "--resume", "/data/runs/learner"]
    volumes:
      - ./config:/config:ro
      - runs:/data/runs
    depends_on:
      replay:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "buoy", "health", "--target", "http://127.0.0.1:50061"]
      interval: 10s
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
    volumes:
      - runs:/runs:ro
    ports:
      - "6006:6006"

  prometheus:
    image: prom/prometheus:v2.53.0
    command: ["--config.file=/etc/prometheus/prometheus.yml"]
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "9090:9090"
    depends_on:
      - replay
      - learner

volumes:
  replay-data:
  runs:
