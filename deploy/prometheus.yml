# Scrapes every buoy process that serves /metrics (compose service names).
global:
  scrape_interval: 5s
scrape_configs:
  - job_name: buoy-replay
    static_configs:
      - targets: ["replay:9100"]
  - job_name: buoy-learner
    static_configs:
      - targets: ["learner:9101"]
